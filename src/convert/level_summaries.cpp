// LevelBuilder's block summaries: the (min, max) of each block and its apron, for the block rows
// that start in a band, encoded into the layer's summary chunk (scv::encode_summary_pairs).
#include <algorithm>
#include <limits>
#include <vector>

#include "convert/level_builder.hpp"

namespace sparsecast::convert_detail {

namespace {

// The (min, max) pair of each block of a block row from the (min, max) over its apron rows and
// layers, per x (lo, hi): windows of four over x, then each block's x span.
template <typename T>
void block_row_pairs(const T* lo, const T* hi, uint32_t dx, const std::vector<std::pair<uint32_t, uint32_t>>& x_spans,
                     T* wlo, T* whi, T* pairs) {
  windows_of_four<T, false>(lo, dx, wlo);
  windows_of_four<T, true>(hi, dx, whi);
  for (size_t bx = 0; bx < x_spans.size(); ++bx) {
    const auto [x0, x1] = x_spans[bx];
    T m, M;
    if (x1 - x0 >= 3) {  // a span of at least four voxels: windows (floats: NaN-free here,
      m = wlo[x1 - 3];   // non-finite voxels are already +-inf in lo/hi)
      M = whi[x1 - 3];
      for (uint32_t x = x0; x + 3 < x1; x += 4) m = std::min(m, wlo[x]), M = std::max(M, whi[x]);
    } else {
      m = lo[x0], M = hi[x0];
      for (uint32_t x = x0 + 1; x <= x1; ++x) m = std::min(m, lo[x]), M = std::max(M, hi[x]);
    }
    pairs[2 * bx] = m;
    pairs[2 * bx + 1] = M;
  }
}

}  // namespace

// Block rows that start in this band (block rows are 4 voxels, brick rows 16 or 32), for every
// layer of the slab: complete layers get their (min, max) pairs, the others accumulate this
// slab's slices of each block row's apron rows into the partial row of that block row (one
// (min, max) per (x, block row): a quarter of a slice). The partial row is the fold of the apron's
// voxels in the order (slab, y, z), each min / max keeping the first of equal values, which is
// the order the whole-slab pass below takes them in: the same bits, +-0 of floats included.
template <typename T>
void LevelBuilder::summarise_band_as(const Slab& s, uint32_t band) {
  uint32_t ry0, ry1;
  band_rows(band, ry0, ry1);
  const uint32_t dx = dims_[0], bx_count = level_.blocks[0];
  const uint32_t by0 = ry0 / scv::kSummaryBlock;
  const uint32_t by1 = std::min(level_.blocks[1], (ry1 + scv::kSummaryBlock - 1) / scv::kSummaryBlock);
  Scratch& scratch = ws_.scratch.local();
  scratch.row_lo.resize(size_t(dx) * sizeof(T));
  scratch.row_hi.resize(size_t(dx) * sizeof(T));
  T* lo = as<T>(scratch.row_lo.data());
  T* hi = as<T>(scratch.row_hi.data());
  scratch.window_lo.resize(size_t(dx) * sizeof(T));
  scratch.window_hi.resize(size_t(dx) * sizeof(T));
  T* wlo = as<T>(scratch.window_lo.data());
  T* whi = as<T>(scratch.window_hi.data());
  scratch.summary_pairs.resize(size_t(bx_count) * 2 * sizeof(T));
  T* pairs = as<T>(scratch.summary_pairs.data());
  std::vector<const T*> rows, shifted;
  for (size_t position = 0; position < layers_.size(); ++position) {
    const Layer& layer = layers_[position];
    T* plo = layer.partial >= 0 ? as<T>(partial_pool_[layer.partial].lo->data()) : nullptr;
    T* phi = layer.partial >= 0 ? as<T>(partial_pool_[layer.partial].hi->data()) : nullptr;
    for (uint32_t by = by0; by < by1; ++by) {
      uint32_t y0, y1;
      grid_.apron_range(1, by, y0, y1);
      rows.clear();
      for (uint32_t y = y0; y <= y1; ++y)
        for (uint32_t z = layer.z_first; z <= layer.z_last; ++z) rows.push_back(as<T>(s.row(z, y)));
      if (!layer.complete) {
        T* l = plo + size_t(by) * dx;
        T* h = phi + size_t(by) * dx;
        if (!layer.has_partial) {
          std::fill(l, l + dx, std::numeric_limits<T>::max());
          std::fill(h, h + dx, std::numeric_limits<T>::lowest());
        }
        reduce_rows(rows.data(), rows.size(), dx, l, h);
        continue;
      }
      if (layer.has_partial) {
        std::copy(plo + size_t(by) * dx, plo + size_t(by + 1) * dx, lo);
        std::copy(phi + size_t(by) * dx, phi + size_t(by + 1) * dx, hi);
      } else {
        std::fill(lo, lo + dx, std::numeric_limits<T>::max());
        std::fill(hi, hi + dx, std::numeric_limits<T>::lowest());
      }
      // The block row's apron rows inside this band and the layer's apron inside this slab
      // (no partial): the apron box lies in the band's bricks, so uniform ones are not read.
      if (!layer.has_partial && y0 >= ry0 && y1 < ry1) {
        for_brick_runs<T>(
            band,
            [&](uint32_t x0, uint32_t x1) {
              shifted.resize(rows.size());
              for (size_t r = 0; r < rows.size(); ++r) shifted[r] = rows[r] + x0;
              reduce_rows(shifted.data(), shifted.size(), x1 - x0, lo + x0, hi + x0);
            },
            [&](uint32_t x0, uint32_t x1, T v) {
              std::fill(lo + x0, lo + x1, v);
              std::fill(hi + x0, hi + x1, v);
            });
      } else {
        reduce_rows(rows.data(), rows.size(), dx, lo, hi);
      }
      block_row_pairs<T>(lo, hi, dx, x_spans_, wlo, whi, pairs);
      scv::encode_summary_pairs(pairs, bx_count, chunk(position) + size_t(by) * bx_count * 2 * sizeof(T));
    }
  }
}

void LevelBuilder::summarise_band(const Slab& s, uint32_t band) {
  scv::visit_voxel_type(type_, [&](auto tag) { summarise_band_as<decltype(tag)>(s, band); });
}

}  // namespace sparsecast::convert_detail

namespace sparsecast::convert_detail {

// A layer's chunk from its partial rows (one (min, max) per (x, block row)) over the whole of its
// apron's slices: what summarise_band_as writes for a layer with a partial and no slices left.
template <typename T>
void LevelBuilder::chunk_from_partial_as(const T* plo, const T* phi, uint8_t* out) {
  const uint32_t dx = dims_[0], bx_count = level_.blocks[0];
  std::vector<T> wlo(dx), whi(dx), pairs(size_t(bx_count) * 2);
  for (uint32_t by = 0; by < level_.blocks[1]; ++by) {
    block_row_pairs<T>(plo + size_t(by) * dx, phi + size_t(by) * dx, dx, x_spans_, wlo.data(), whi.data(), pairs.data());
    scv::encode_summary_pairs(pairs.data(), bx_count, out + size_t(by) * bx_count * 2 * sizeof(T));
  }
}

void LevelBuilder::finish_deferred(const std::vector<OpenLayer>& previous) {
  if (previous.size() != deferred_.size())
    throw Error("internal error: " + std::to_string(previous.size()) + " open block layers handed over for " +
                std::to_string(deferred_.size()) + " deferred ones");
  std::vector<uint8_t> chunk(chunk_bytes_);
  for (size_t i = 0; i < deferred_.size(); ++i) {
    Deferred& d = deferred_[i];
    const OpenLayer& p = previous[i];
    if (p.index != d.index || !p.lo || !p.hi)
      throw Error("internal error: the open block layers handed over do not match the deferred ones");
    scv::visit_voxel_type(type_, [&](auto tag) {
      using T = decltype(tag);
      // The previous part's slices come first (the one-process order: its partial, then this
      // slab's), so that a value equal to the other part's keeps the previous part's bits.
      const size_t n = partial_bytes_ / sizeof(T);
      const T *plo = as<T>(p.lo->data()), *phi = as<T>(p.hi->data());
      T *dlo = as<T>(d.lo->data()), *dhi = as<T>(d.hi->data());
      for (size_t k = 0; k < n; ++k) {
        dlo[k] = dlo[k] < plo[k] ? dlo[k] : plo[k];
        dhi[k] = dhi[k] > phi[k] ? dhi[k] : phi[k];
      }
      chunk_from_partial_as<T>(as<T>(d.lo->data()), as<T>(d.hi->data()), chunk.data());
    });
    Bytes packed;
    packed.reserve(ZSTD_compressBound(chunk_bytes_));
    ws_.compress_into(chunk.data(), chunk_bytes_, packed, true);
    scv::SummaryEntry& e = summaries_[d.index];
    e.crc = scv::crc32(packed.data(), packed.size());
    e.bytes = uint32_t(packed.size());
    mark(d.slab, 1);
    e.offset = out_.append(packed.data(), packed.size());
  }
  deferred_.clear();
}

}  // namespace sparsecast::convert_detail
