// LevelBuilder's slab loop: the band tasks of a slab, the block layers a slab touches (complete or
// carried over), the writes of bricks, summary chunks and indexes, and the feed to the next level.
#include "convert/level_builder.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast::convert_detail {

LevelBuilder::LevelBuilder(const Dims& dims, VoxelType type, Output& out, Workspace& ws, LevelBuilder* next)
    : dims_(dims), type_(type), vs_(voxel_size(type)), brick_(scv::brick_shape_for(type)), out_(out), ws_(ws),
      next_(next) {
  grid_ = make_block_grid(dims, scv::kSummaryBlock);
  for (uint32_t bx = 0; bx < grid_.map[0]; ++bx) {
    uint32_t x0, x1;
    grid_.apron_range(0, bx, x0, x1);
    x_spans_.push_back({x0, x1});
  }
  for (int a = 0; a < 3; ++a) {
    level_.dims[a] = dims[a];
    level_.bricks[a] = checked::ceil_div(dims[a], brick_[a]);
    level_.blocks[a] = grid_.map[a];
  }
  slice_bytes_ = size_t(dims[0]) * dims[1] * vs_;
  bricks_.resize(level_.brick_count());
  summaries_.resize(level_.blocks[2]);
  if (next_) {
    child_dims_ = scv::next_level_dims(dims_);
    child_slice_bytes_ = size_t(child_dims_[0]) * child_dims_[1] * vs_;
    child_slab_ = std::make_unique<SlabBuffer>(child_slice_bytes_ * std::min(brick_[2], child_dims_[2]));
  }
  // A slab of d slices touches the layers whose apron [4b - 1, 4b + 4] meets it: at most
  // d / 4 + 2 of them.
  chunk_bytes_ = scv::summary_chunk_bytes(level_, type_);
  chunk_slots_ = brick_[2] / scv::kSummaryBlock + 2;
  chunk_area_ = std::make_unique<SlabBuffer>(chunk_bytes_ * chunk_slots_);
}

void LevelBuilder::process_slab(const uint8_t* slab, const BandRowReader* read, uint32_t z0, uint32_t count) {
  if (z0 != next_z_ || z0 % brick_[2] != 0 || (count != brick_[2] && z0 + count != dims_[2]))
    throw Error("internal error: slab out of order");
  next_z_ = z0 + count;
  const bool last = next_z_ == dims_[2];
  const size_t row_bytes = size_t(dims_[0]) * vs_;
  const Slab whole{slab, z0, count, 0, slice_bytes_, row_bytes};
  plan_layers(whole, last);
  const uint32_t bands = level_.bricks[1];
  // The bricks and chunks of two slabs back are in the file before their buffers are reused
  // (the writer thread writes them from these buffers; usually long done).
  SlabOut& set = slab_out_[slab_parity_];
  slab_parity_ ^= 1;
  current_ = &set;
  out_.wait_written(set.end);
  set.bands.resize(bands);
  tbb::parallel_for(uint32_t(0), bands, [&](uint32_t band) {
    Slab s = whole;
    if (read) {
      uint32_t y0, y1;
      band_rows_read(band, y0, y1);
      std::vector<uint8_t>& rows = ws_.scratch.local().band_rows;
      rows.resize(size_t(y1 - y0) * row_bytes * count);
      (*read)(z0, count, y0, y1 - y0, rows.data());
      s = Slab{rows.data(), z0, count, y0, size_t(y1 - y0) * row_bytes, row_bytes};
    }
    make_band_bricks(s, band);
    summarise_band(s, band);
    if (next_) downsample_band(s, band);
  });
  append_bricks(z0 / brick_[2]);
  finish_layers();
  set.end = out_.offset();
  if (next_) feed_child(z0, count, last);
}

void LevelBuilder::write_indexes() {
  std::vector<uint8_t> bytes(bricks_.size() * scv::kBrickEntryBytes);
  for (size_t i = 0; i < bricks_.size(); ++i) scv::encode_brick_entry(bricks_[i], &bytes[i * scv::kBrickEntryBytes]);
  level_.brick_index_offset = out_.append(bytes.data(), bytes.size());
  bytes.assign(summaries_.size() * scv::kSummaryEntryBytes, 0);
  for (size_t i = 0; i < summaries_.size(); ++i)
    scv::encode_summary_entry(summaries_[i], &bytes[i * scv::kSummaryEntryBytes]);
  level_.summary_index_offset = out_.append(bytes.data(), bytes.size());
}

int LevelBuilder::find_partial(uint32_t layer) const {
  for (size_t i = 0; i < partial_pool_.size(); ++i)
    if (partial_pool_[i].layer == int(layer)) return int(i);
  return -1;
}

void LevelBuilder::plan_layers(const Slab& s, bool last) {
  layers_.clear();
  const uint32_t z_end = s.z0 + s.count;
  for (uint32_t b = layers_done_; b < level_.blocks[2]; ++b) {
    uint32_t lz0, lz1;
    grid_.apron_range(2, b, lz0, lz1);
    if (lz0 >= z_end) break;
    Layer layer;
    layer.index = b;
    layer.z_first = std::max(lz0, s.z0);
    layer.z_last = std::min(lz1, z_end - 1);
    layer.complete = lz1 < z_end || last;
    layer.partial = find_partial(b);
    layer.has_partial = layer.partial >= 0;
    if (!layer.complete && !layer.has_partial) {
      for (size_t i = 0; i < partial_pool_.size() && layer.partial < 0; ++i)
        if (partial_pool_[i].layer < 0) layer.partial = int(i);
      if (layer.partial < 0) {
        layer.partial = int(partial_pool_.size());
        partial_pool_.emplace_back();
      }
      Partial& p = partial_pool_[layer.partial];
      p.layer = int(b);
      if (!p.lo) p.lo = std::make_unique<SlabBuffer>(slice_bytes_), p.hi = std::make_unique<SlabBuffer>(slice_bytes_);
    }
    if (layers_.size() == chunk_slots_) throw Error("internal error: more block layers in a slab than planned");
    layers_.push_back(layer);
  }
}

// Rows [y0, y1) a band task reads: its own rows and the y aprons of the block rows that start
// in it (one row above; below, up to the level's last row for the level's last block row).
void LevelBuilder::band_rows_read(uint32_t band, uint32_t& y0, uint32_t& y1) const {
  band_rows(band, y0, y1);
  const uint32_t by0 = y0 / scv::kSummaryBlock;
  const uint32_t by1 = std::min(level_.blocks[1], (y1 + scv::kSummaryBlock - 1) / scv::kSummaryBlock);
  if (by0 < by1) {
    uint32_t first, last;
    grid_.apron_range(1, by0, first, last);
    y0 = std::min(y0, first);
    grid_.apron_range(1, by1 - 1, first, last);
    y1 = std::max(y1, last + 1);
  }
}

// Writes the summary chunks of the layers completed by this slab, in layer order.
void LevelBuilder::finish_layers() {
  std::vector<Bytes>& packed = current_->packed;
  if (packed.size() < layers_.size()) packed.resize(layers_.size());
  std::vector<uint32_t> crcs(layers_.size());
  tbb::parallel_for(size_t(0), layers_.size(), [&](size_t i) {
    if (!layers_[i].complete) return;
    packed[i].clear();
    packed[i].reserve(ZSTD_compressBound(chunk_bytes_));
    ws_.compress_into(chunk(i), chunk_bytes_, packed[i], true);
    crcs[i] = scv::crc32(packed[i].data(), packed[i].size());
  });
  for (size_t i = 0; i < layers_.size(); ++i) {
    if (!layers_[i].complete) continue;
    if (layers_[i].index != layers_done_) throw Error("internal error: block layers out of order");
    scv::SummaryEntry& e = summaries_[layers_done_++];
    e.crc = crcs[i];
    e.bytes = uint32_t(packed[i].size());
    e.offset = out_.append_borrowed(packed[i].data(), packed[i].size());
    if (layers_[i].partial >= 0) partial_pool_[layers_[i].partial].layer = -1;  // free for reuse
  }
  layers_.clear();
  if (next_z_ == dims_[2]) partial_pool_.clear(), chunk_area_.reset();
}

// One write per band; bricks in brick-number order.
void LevelBuilder::append_bricks(uint32_t bz) {
  const uint32_t nx = level_.bricks[0];
  const size_t per_layer = size_t(nx) * level_.bricks[1];
  for (uint32_t band = 0; band < level_.bricks[1]; ++band) {
    BandOut& out = current_->bands[band];
    const uint64_t base = out_.append_borrowed(out.payload.data(), out.payload.size());
    for (uint32_t bx = 0; bx < nx; ++bx) {
      scv::BrickEntry& e = bricks_[size_t(bz) * per_layer + size_t(band) * nx + bx];
      e = out.entries[bx];
      if (e.bytes) e.offset += base;
      level_.compressed_bytes += e.bytes;
    }
    level_.raw_bytes += out.raw;
    range_.merge(out.range);  // the level's value range, from its bricks
  }
}

// Hands the child slab to the next level once it holds one brick depth (or the level's end).
void LevelBuilder::feed_child(uint32_t z0, uint32_t count, bool last) {
  const uint32_t filled_to = (z0 + count + 1) / 2;
  const uint32_t depth = next_->slab_depth();
  if (filled_to - child_filled_z0_ == depth || (last && filled_to > child_filled_z0_)) {
    next_->push_slab(child_slab_->data(), child_filled_z0_, filled_to - child_filled_z0_);
    child_filled_z0_ = filled_to;
  }
  if (last) {
    child_slab_.reset();
  }
}

}  // namespace sparsecast::convert_detail
