// LevelBuilder's slab loop: the band tasks of a slab in waves, the block layers a slab touches
// (complete or carried over), the writes of bricks and summary chunks, and the feed to
// the next level.
#include "convert/level_builder.hpp"

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>

#include "convert/index_spill.hpp"
#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast::convert_detail {

LevelBuilder::LevelBuilder(const Dims& dims, VoxelType type, Output& out, Workspace& ws, LevelBuilder* next,
                           uint32_t level)
    : dims_(dims), level_index_(level), z_end_(dims[2]), type_(type), vs_(voxel_size(type)), brick_(scv::brick_shape_for(type)), out_(out), ws_(ws),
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
  partial_bytes_ = size_t(dims[0]) * level_.blocks[1] * vs_;
  if (ws_.spill)
    slab_entries_.resize(size_t(level_.bricks[0]) * level_.bricks[1]);
  else
    bricks_.resize(level_.brick_count());
  summaries_.resize(level_.blocks[2]);
  if (next_) {
    child_dims_ = scv::next_level_dims(dims_);
    child_slice_bytes_ = size_t(child_dims_[0]) * child_dims_[1] * vs_;
    child_slab_ = std::make_unique<SlabBuffer>(child_slice_bytes_ * std::min(brick_[2], child_dims_[2]));
    window_child_ = child_slice_bytes_ * std::min(brick_[2], child_dims_[2]) > ws_.banding.window_bytes;
    park_child_ = window_child_;
  }
  // A slab of d slices touches the layers whose apron [4b - 1, 4b + 4] meets it: at most
  // d / 4 + 2 of them.
  chunk_bytes_ = scv::summary_chunk_bytes(level_, type_);
  chunk_slots_ = brick_[2] / scv::kSummaryBlock + 2;
  chunk_area_ = std::make_unique<SlabBuffer>(chunk_bytes_ * chunk_slots_);
  stream_chunks_ = chunk_bytes_ * chunk_slots_ > ws_.banding.stream_bytes;
  if (stream_chunks_) streams_.resize(chunk_slots_);
  // Waves of four bands per thread: the threads idle at the end of a wave for at most about a
  // band each, a quarter of a wave. A wave of a 34640-wide uint8 level on two threads is 256 rows,
  // which fill 2.2 MB of rows of the child's slab and 1.1 MB of each chunk: what a level holds
  // of those is a few waves' worth (plus what ChunkStream keeps and whole 2 MiB pages).
  wave_bands_ = level_.bricks[1];
  if (stream_chunks_ || window_child_)
    wave_bands_ = ws_.banding.wave_bands
                      ? ws_.banding.wave_bands
                      : std::max<uint32_t>(8, 4 * uint32_t(tbb::this_task_arena::max_concurrency()));
  stream_bricks_ = ws_.stream_top_bricks && level == 0 && wave_bands_ < level_.bricks[1];
  if (stream_bricks_) ring_.resize(2 * size_t(wave_bands_));
}

void LevelBuilder::set_range(uint32_t z_begin, uint32_t z_end) {
  if (next_z_ != z_begin_ || z_begin % brick_[2] != 0 || z_end > dims_[2] || z_begin >= z_end ||
      (z_end % brick_[2] != 0 && z_end != dims_[2]))
    throw Error("internal error: bad level range");
  z_begin_ = next_z_ = z_begin;
  z_end_ = z_end;
  child_filled_z0_ = z_begin / 2;
  // The first block layer whose apron reaches z_begin (aprons grow with the layer index).
  uint32_t b = 0;
  for (uint32_t lz0, lz1; b < level_.blocks[2]; ++b) {
    grid_.apron_range(2, b, lz0, lz1);
    if (lz1 >= z_begin) break;
  }
  first_layer_ = layers_done_ = b;
}

void LevelBuilder::set_child_sink(ChildSink sink) {
  if (next_) throw Error("internal error: a level with a next level has no child sink");
  sink_ = std::move(sink);
  child_dims_ = scv::next_level_dims(dims_);
  child_slice_bytes_ = size_t(child_dims_[0]) * child_dims_[1] * vs_;
  child_slab_ = std::make_unique<SlabBuffer>(child_slice_bytes_ * std::min(brick_[2], child_dims_[2]));
}

std::vector<LevelBuilder::OpenLayer> LevelBuilder::take_handoff() {
  std::vector<OpenLayer> open;
  for (Partial& p : partial_pool_) {
    if (p.layer < 0) continue;
    OpenLayer o;
    o.index = uint32_t(p.layer);
    o.lo = std::move(p.lo);
    o.hi = std::move(p.hi);
    open.push_back(std::move(o));
  }
  std::sort(open.begin(), open.end(), [](const OpenLayer& a, const OpenLayer& b) { return a.index < b.index; });
  partial_pool_.clear();
  return open;
}

void LevelBuilder::mark(uint32_t slab, int part) {
  out_.mark(segment_key(level_index_, slab, part, ws_.level0_slabs, ws_.channel));
}

void LevelBuilder::begin_slab(const uint8_t* slab, const BandRows* read, uint32_t z0, uint32_t count,
                              uint8_t* releasable) {
  if (z0 != next_z_ || z0 % brick_[2] != 0 || (count != brick_[2] && z0 + count != dims_[2]))
    throw Error("internal error: slab out of order");
  next_z_ = z0 + count;
  const bool last = next_z_ == dims_[2];
  slab_ = Slab{slab, z0, count, 0, slice_bytes_, size_t(dims_[0]) * vs_};
  read_ = read;
  releasable_ = releasable;
  bands_done_ = rows_released_ = parked_to_ = 0;
  plan_layers(slab_, last);
  // The bricks and chunks of two slabs back are in the file before their buffers are reused
  // (the writer thread writes them from these buffers; usually long done).
  SlabOut& set = slab_out_[slab_parity_];
  slab_parity_ ^= 1;
  current_ = &set;
  out_.wait_written(set.end);
  set.bands.resize(level_.bricks[1]);
  if (stream_chunks_) {
    if (set.packed.size() < layers_.size()) set.packed.resize(layers_.size());
    for (size_t i = 0; i < layers_.size(); ++i) {
      if (!layers_[i].complete) continue;
      set.packed[i].clear();
      // Untouched beyond what is written; the slack is ChunkStream's room for its last call.
      set.packed[i].reserve(ZSTD_compressBound(chunk_bytes_) + ZSTD_CStreamOutSize());
      streams_[i].start(chunk(i), chunk_bytes_, ws_.chunk_level());
    }
  }
  feeds_child_ = false;
  if (next_) {
    child_filled_to_ = (z0 + count + 1) / 2;
    const uint32_t n = child_filled_to_ - child_filled_z0_;
    feeds_child_ = n == next_->slab_depth() || (last && n > 0);
    if (feeds_child_)
      next_->begin_slab(child_slab_->data(), nullptr, child_filled_z0_, n, window_child_ ? child_slab_->data() : nullptr);
  } else if (sink_) {
    child_filled_z0_ = z0 / 2;  // each slab's child slices go to the sink at its end
    child_filled_to_ = (z0 + count + 1) / 2;
  }
}

void LevelBuilder::advance(uint32_t rows_ready) {
  const uint32_t bands = level_.bricks[1];
  while (bands_done_ < bands) {
    const uint32_t limit = bands - bands_done_ > wave_bands_ ? bands_done_ + wave_bands_ : bands;
    uint32_t end = bands_done_;
    for (uint32_t y0, y1; end < limit; ++end) {
      band_rows_read(end, y0, y1);
      if (y1 > rows_ready) break;
    }
    if (end == bands_done_) return;
    run_bands(bands_done_, end);
    if (stream_bricks_) {
      if (bands_done_ == 0) mark(slab_.z0 / brick_[2], 0);
      append_bands(slab_.z0 / brick_[2], bands_done_, end);
    }
    bands_done_ = end;
    after_wave();
  }
}

void LevelBuilder::run_bands(uint32_t b0, uint32_t b1) {
  if (read_ && read_->prepare) {
    uint32_t y0, y1, first, last;
    band_rows_read(b0, y0, y1);
    band_rows_read(b1 - 1, first, last);
    read_->prepare(slab_.z0, slab_.count, y0, last - y0);
  }
  // A ring slot is rewritten once the writer has written what it held (two waves back).
  if (stream_bricks_)
    for (uint32_t b = b0; b < b1; ++b) out_.wait_written(ring_[b % ring_.size()].end);
  tbb::parallel_for(b0, b1, [&](uint32_t band) {
    Slab s = slab_;
    if (read_) {
      uint32_t y0, y1;
      band_rows_read(band, y0, y1);
      std::vector<uint8_t>& rows = ws_.scratch.local().band_rows;
      rows.resize(size_t(y1 - y0) * s.row_bytes * s.count);
      read_->read(s.z0, s.count, y0, y1 - y0, rows.data());
      s = Slab{rows.data(), s.z0, s.count, y0, size_t(y1 - y0) * s.row_bytes, s.row_bytes};
    }
    make_band_bricks(s, band);
    summarise_band(s, band);
    if (next_ || sink_) downsample_band(s, band);
  });
}

// Between waves (the last one's work is end_slab's): the complete layers' chunks are compressed
// up to the block rows written, the input rows that no later band reads are released, and the
// child runs the bands whose rows are now in (band b wrote child rows [b h / 2, (b + 1) h / 2)).
void LevelBuilder::after_wave() {
  if (bands_done_ == level_.bricks[1]) return;
  if (stream_chunks_) {
    const size_t ready = size_t(block_rows_done()) * level_.blocks[0] * 2 * vs_;
    tbb::parallel_for(size_t(0), layers_.size(), [&](size_t i) {
      if (layers_[i].complete) streams_[i].feed(ready, current_->packed[i]);
    });
  }
  if (releasable_) {
    uint32_t y0, y1;
    band_rows_read(bands_done_, y0, y1);  // later bands read from y0 on (band_rows_read grows)
    for (uint32_t k = 0; k < slab_.count; ++k)
      release_span(releasable_ + k * slab_.slice_stride, rows_released_ * slab_.row_bytes, y0 * slab_.row_bytes);
    rows_released_ = y0;
  }
  const uint32_t child_rows = std::min(child_dims_[1], bands_done_ * brick_[1] / 2);
  if (park_child_ && next_ && !feeds_child_) park_child(parked_to_, child_rows);
  if (feeds_child_) {
    restore_child(child_rows);
    next_->advance(child_rows);
  }
}

void LevelBuilder::park_child(uint32_t j0, uint32_t j1) {
  if (j1 <= j0) return;
  const uint32_t slot0 = slab_.z0 / 2 - child_filled_z0_, count = (slab_.count + 1) / 2;
  const size_t row = size_t(child_dims_[0]) * vs_, first = parked_.size();
  parked_.resize(first + count);
  tbb::parallel_for(uint32_t(0), count, [&](uint32_t k) {
    ParkedRows& p = parked_[first + k];
    p.slot = slot0 + k, p.j0 = j0, p.j1 = j1;
    uint8_t* slice = child_slab_->data() + size_t(p.slot) * child_slice_bytes_;
    Bytes& packed = ws_.scratch.local().parked;
    packed.clear();
    ws_.compress_into(slice + j0 * row, (j1 - j0) * row, packed, true);
    p.packed.assign(packed.data(), packed.data() + packed.size());
    release_span(slice, j0 * row, j1 * row);
  });
  parked_to_ = j1;
}

void LevelBuilder::restore_child(uint32_t rows) {
  size_t end = parked_restored_;
  while (end < parked_.size() && parked_[end].j0 < rows) ++end;
  if (end == parked_restored_) return;
  const size_t row = size_t(child_dims_[0]) * vs_;
  tbb::parallel_for(parked_restored_, end, [&](size_t i) {
    ParkedRows& p = parked_[i];
    uint8_t* dst = child_slab_->data() + size_t(p.slot) * child_slice_bytes_ + p.j0 * row;
    const size_t bytes = (p.j1 - p.j0) * row;
    thread_local std::unique_ptr<ZSTD_DCtx, decltype(&ZSTD_freeDCtx)> dctx{ZSTD_createDCtx(), &ZSTD_freeDCtx};
    const size_t n = ZSTD_decompressDCtx(dctx.get(), dst, bytes, p.packed.data(), p.packed.size());
    if (ZSTD_isError(n) || n != bytes) throw Error("internal error: parked child rows do not decompress");
    std::vector<uint8_t>().swap(p.packed);
  });
  parked_restored_ = end;
  if (parked_restored_ == parked_.size()) parked_.clear(), parked_restored_ = 0;
}

// Block rows whose pairs the bands done wrote: those that start in them (summarise_band).
uint32_t LevelBuilder::block_rows_done() const {
  uint32_t y0, y1;
  band_rows(bands_done_ - 1, y0, y1);
  return std::min(level_.blocks[1], (y1 + scv::kSummaryBlock - 1) / scv::kSummaryBlock);
}

void LevelBuilder::end_slab() {
  if (bands_done_ != level_.bricks[1]) throw Error("internal error: slab ended before all its bands");
  if (park_child_ && next_ && !feeds_child_) park_child(parked_to_, child_dims_[1]);
  if (!stream_bricks_) {
    mark(slab_.z0 / brick_[2], 0);
    append_bands(slab_.z0 / brick_[2], 0, level_.bricks[1]);
  }
  if (ws_.spill) ws_.spill->append(ws_.channel, level_index_, slab_entries_.data(), slab_entries_.size());
  finish_layers();
  current_->end = out_.offset();
  if (sink_) sink_(child_slab_->data(), child_filled_z0_, child_filled_to_ - child_filled_z0_);
  if (feeds_child_) {
    restore_child(child_dims_[1]);
    next_->advance(child_dims_[1]);
    next_->end_slab();
    child_filled_z0_ = child_filled_to_;
  }
  if (next_ && next_z_ == dims_[2]) child_slab_.reset();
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
    // Reaching below this part's range (set_range): this part's slices go into a partial, kept
    // for finish_deferred (an apron is at most 10 slices, a slab at least 16: the first slab
    // completes it).
    layer.deferred = lz0 < z_begin_;
    if (layer.deferred && !layer.complete) throw Error("internal error: a deferred block layer spans two slabs");
    if (layer.deferred) layer.complete = false;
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
      if (!p.lo) p.lo = std::make_unique<SlabBuffer>(partial_bytes_), p.hi = std::make_unique<SlabBuffer>(partial_bytes_);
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
    if (stream_chunks_) {
      streams_[i].finish(packed[i]);
    } else {
      packed[i].clear();
      packed[i].reserve(ZSTD_compressBound(chunk_bytes_));
      ws_.compress_into(chunk(i), chunk_bytes_, packed[i], true);
    }
    crcs[i] = scv::crc32(packed[i].data(), packed[i].size());
  });
  for (size_t i = 0; i < layers_.size(); ++i) {
    if (!layers_[i].deferred) continue;
    if (layers_[i].index != layers_done_) throw Error("internal error: block layers out of order");
    Partial& p = partial_pool_[layers_[i].partial];
    deferred_.push_back(Deferred{layers_done_++, slab_.z0 / brick_[2], std::move(p.lo), std::move(p.hi)});
    p.layer = -1;
  }
  mark(slab_.z0 / brick_[2], 2);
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
  if (next_z_ == z_end_) chunk_area_.reset(), streams_.clear();
  if (next_z_ == dims_[2]) partial_pool_.clear();  // elsewhere: take_handoff
}

// One write per band; bricks in brick-number order.
void LevelBuilder::append_bands(uint32_t bz, uint32_t b0, uint32_t b1) {
  const uint32_t nx = level_.bricks[0];
  const size_t per_layer = size_t(nx) * level_.bricks[1];
  for (uint32_t band = b0; band < b1; ++band) {
    BandOut& out = current_->bands[band];
    Bytes& payload = payload_of(band);
    const uint64_t base = out_.append_borrowed(payload.data(), payload.size());
    if (stream_bricks_) ring_[band % ring_.size()].end = base + payload.size();
    scv::BrickEntry* row = ws_.spill ? slab_entries_.data() + size_t(band) * nx
                                     : bricks_.data() + size_t(bz) * per_layer + size_t(band) * nx;
    for (uint32_t bx = 0; bx < nx; ++bx) {
      scv::BrickEntry& e = row[bx];
      e = out.entries[bx];
      if (external_) continue;  // no payload (set_external)
      if (e.bytes) e.offset += base;
      level_.compressed_bytes += e.bytes;
    }
    level_.raw_bytes += out.raw;
    range_.merge(out.range);  // the level's value range, from its bricks
  }
}

}  // namespace sparsecast::convert_detail
