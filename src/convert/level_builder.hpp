#pragma once
// LevelBuilder: one pyramid level of the converter (bricks, block summaries, the 2x step to the
// next level), declared here; its parts are level_builder.cpp (slabs, layers, indexes),
// level_bricks.cpp (band gather and compression), level_summaries.cpp (block summaries) and
// downsample.cpp (the 2x2x2 step).
#include <cstdint>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "convert/chunk_stream.hpp"
#include "convert/convert_output.hpp"
#include "convert/convert_workspace.hpp"
#include "convert/range_kernels.hpp"
#include "maps/block_grid.hpp"
#include "core/volume.hpp"
#include "io/scv_format.hpp"

namespace sparsecast::convert_detail {

// Reads rows [y, y + rows) of slices [z, z + count) of level 0 into dst, slice after slice (x
// fastest); called by several band tasks at once.
using BandRowReader = std::function<void(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst)>;
struct BandRows {
  BandRowReader read;
  // Called before each wave of band tasks with the rows they will read, [y, y + rows) of slices
  // [z, z + count) (SlabSource::prepare_rows).
  std::function<void(uint32_t z, uint32_t count, uint32_t y, uint32_t rows)> prepare;
};

// One pyramid level: receives its slices a slab (one brick depth) at a time, writes its bricks
// and block summaries, and feeds its 2x downsampled slices to the next level in slabs of that
// level's brick depth.
//
// A slab is processed in bands of one brick row (brick height x level width x slab depth, 2 MiB
// for 2048-wide uint8): each band task compresses its bricks, summarises the block rows that
// start in it and downsamples the rows it holds, so the band is read from memory once and then
// from cache. Bands are the parallel tasks (64 per slab at 2048^2).
//
// Large slices (ConvertBanding; a 34640^2 uint8 page is 1.2 GB, its next level's slice 300 MB,
// one layer of its summaries 150 MB) are processed in waves of bands, top to bottom: after each
// wave the summary chunks are compressed as far as their rows are written (ChunkStream), and the
// next level runs the bands whose rows (and apron) the wave completed and releases the rows of
// its slab that no later band reads. Each level then holds a few waves of rows, not slices. The
// file is the same: every level still appends its bricks and chunks when its slab ends, the
// parent's before the child's.
class LevelBuilder {
 public:
  // `level`: this level's number, for the file's segment marks (segment_key).
  LevelBuilder(const Dims& dims, VoxelType type, Output& out, Workspace& ws, LevelBuilder* next, uint32_t level = 0);

  // One rank's part of a distributed convert (parallel_convert.cpp): slices [z_begin, z_end) of
  // this level, both multiples of the brick depth (z_end: or the level's end). Block layers whose
  // apron reaches below z_begin are "deferred": this part's (min, max) of them is kept and
  // finished with the previous part's (finish_deferred); layers still open at z_end are handed
  // to the next part (take_handoff). Without a call, the whole level, as before. Called before
  // the first slab.
  void set_range(uint32_t z_begin, uint32_t z_end);
  // Without a next level: the 2x downsampled slices of each slab are made all the same and
  // handed to `sink` (slices [z0, z0 + count) of the next level) at the end of the slab.
  using ChildSink = std::function<void(const uint8_t* slices, uint32_t z0, uint32_t count)>;
  void set_child_sink(ChildSink sink);
  // A block layer's per-(x, block row) (min, max) over its apron rows and the part of its apron z
  // range one rank saw: the builder's own buffers, moved out (take_handoff), sent from and
  // received into in place.
  struct OpenLayer {
    uint32_t index = 0;
    std::unique_ptr<SlabBuffer> lo, hi;  // partial_bytes() each
  };
  std::vector<OpenLayer> take_handoff();
  // Merges the previous part's open layers into the deferred ones, writes their summary chunks
  // (marked where the whole-volume run writes them) and records them.
  void finish_deferred(const std::vector<OpenLayer>& previous);

  // An in-place index's external level (convert/zarr_index.cpp): bricks are ranged and
  // checksummed (CRC-32 of the voxels) but not stored; a non-uniform brick's entry gets
  // bytes = scv::kExternalSizeUnknown for the caller to replace by its chunk's size. Summaries and
  // the next level are made as for a stored level. Called before the first slab.
  void set_external(bool external) { external_ = external; }

  uint32_t slab_depth() const { return brick_[2]; }
  size_t slice_bytes() const { return slice_bytes_; }
  // One (min, max) buffer of an open block layer: a value per (x, block row), a quarter of a slice.
  size_t partial_bytes() const { return partial_bytes_; }

  // Slices [z0, z0 + count) at `slab`: one brick layer, so z0 is a multiple of the brick depth
  // and count is the brick depth, or what is left at the end of the level.
  void push_slab(const uint8_t* slab, uint32_t z0, uint32_t count) {
    begin_slab(slab, nullptr, z0, count, nullptr);
    advance(dims_[1]);
    end_slab();
  }

  // The same slices, read by each band task itself, just the rows it needs: the rows then come
  // to the task once, into a buffer that stays in cache.
  void push_slab_rows(const BandRows& read, uint32_t z0, uint32_t count) {
    begin_slab(nullptr, &read, z0, count, nullptr);
    advance(dims_[1]);
    end_slab();
  }

  // The level record (its index offsets unset: the converter writes every channel's indexes) and
  // the entries, whose offsets are absolute in the file.
  const scv::Level& level() const { return level_; }
  const std::vector<scv::BrickEntry>& bricks() const { return bricks_; }
  const std::vector<scv::SummaryEntry>& summaries() const { return summaries_; }
  const Range& value_range() const { return range_; }
  bool complete() const {
    return next_z_ == z_end_ && (z_begin_ > 0 || z_end_ < dims_[2] || layers_done_ == level_.blocks[2]);
  }
  uint32_t z_begin() const { return z_begin_; }
  uint32_t z_end() const { return z_end_; }
  // Block layers [first_layer(), layers_done()) are this part's (recorded in summaries()).
  uint32_t first_layer() const { return first_layer_; }
  uint32_t layers_done() const { return layers_done_; }

 private:
  // The slices [z0, z0 + count) a band task reads: a whole slab in memory (rows from 0, slices
  // slice_bytes_ apart) or the band's own rows read from the source (rows from y_first).
  struct Slab {
    const uint8_t* data;
    uint32_t z0, count;
    uint32_t y_first = 0;
    size_t slice_stride = 0, row_bytes = 0;
    const uint8_t* row(uint32_t z, uint32_t y) const {
      return data + size_t(z - z0) * slice_stride + size_t(y - y_first) * row_bytes;
    }
  };
  // The bricks of one band (brick row) of the current slab; reused, so capacity is kept.
  struct BandOut {
    Bytes payload;  // the band's non-empty bricks, compressed, back to back
    std::vector<scv::BrickEntry> entries;  // offset: relative to the band's payload
    std::vector<uint8_t> uniform;  // per brick: all one voxel value (no payload)
    Range range;
    uint64_t raw = 0;
  };
  // A block layer with slices in the current slab. `complete`: its whole z apron is available
  // now, and the band tasks write its (min, max) pairs into chunk(position); otherwise
  // they accumulate the slab's slices into partial_pool_[partial] (one (min, max) per (x, block
  // row), over the block row's apron rows), which the next slab starts from. Both pools keep their memory across slabs.
  struct Layer {
    uint32_t index = 0, z_first = 0, z_last = 0;  // apron slices within this slab
    bool complete = false, has_partial = false;
    bool deferred = false;  // its apron reaches below z_begin_ (set_range): finished later
    int partial = -1;
  };
  struct Partial {
    int layer = -1;  // -1: free
    std::unique_ptr<SlabBuffer> lo, hi;  // partial_bytes_ each
  };

  // Summary chunk of layers_[position] (the pairs of one block layer).
  uint8_t* chunk(size_t position) { return chunk_area_->data() + position * chunk_bytes_; }

  // A slab in three steps (push_slab; the parent drives its child's): begin_slab plans it;
  // advance(rows) runs, in waves, the bands whose rows are all among rows [0, rows) of every
  // slice (they must be written by then); end_slab, once all rows are in, writes its bricks and
  // chunks, then ends the child's slab if this one completed it. `releasable`: `slab` again,
  // writable, where the rows of it that no later band reads are to be released (the parent's
  // child slab, fed in waves).
  void begin_slab(const uint8_t* slab, const BandRows* read, uint32_t z0, uint32_t count, uint8_t* releasable);
  void advance(uint32_t rows_ready);
  void end_slab();
  void run_bands(uint32_t b0, uint32_t b1);
  void after_wave();
  // park_child_: the child rows [j0, j1) of the slices this slab downsampled, compressed and
  // released (a slab that does not begin the child's slab); restore_child(rows): the parked
  // rows of the child's slab up to `rows`, back in place before the child's bands read them.
  void park_child(uint32_t j0, uint32_t j1);
  void restore_child(uint32_t rows);
  uint32_t block_rows_done() const;
  int find_partial(uint32_t layer) const;
  void plan_layers(const Slab& s, bool last);
  // The three parts of a band task, each dispatching on the voxel type to its typed loop (_as<T>).
  void make_band_bricks(const Slab& s, uint32_t band);  // level_bricks.cpp
  void summarise_band(const Slab& s, uint32_t band);    // level_summaries.cpp
  void downsample_band(const Slab& s, uint32_t band);   // downsample.cpp
  template <typename T>
  void make_band_bricks_as(const Slab& s, uint32_t band);
  template <typename T>
  void summarise_band_as(const Slab& s, uint32_t band);
  template <typename T>
  void downsample_band_as(const Slab& s, uint32_t band);
  void finish_layers();
  // Appends the payloads of bands [b0, b1) of brick layer bz and records their entries (in
  // bricks_, or in slab_entries_ for the spill).
  void append_bands(uint32_t bz, uint32_t b0, uint32_t b1);
  // Where band `band`'s compressed bricks are written: its BandOut's, or with stream_bricks_ a
  // slot of the ring.
  Bytes& payload_of(uint32_t band) {
    return stream_bricks_ ? ring_[band % ring_.size()].bytes : current_->bands[band].payload;
  }
  // The file's segment mark before the bricks (0), deferred chunks (1) and other chunks (2) of
  // this level's slab `slab`: Output::mark.
  void mark(uint32_t slab, int part);
  template <typename T>
  void chunk_from_partial_as(const T* plo, const T* phi, uint8_t* out);

  // Calls busy(x0, x1) for each run of non-uniform bricks of the band and flat(x0, x1, v) for
  // each uniform brick of value v, with [x0, x1) the voxel columns they cover. A uniform brick
  // holds no voxel but v (bit for bit for floats, and never a non-finite one), so any min, max
  // or mean taken inside it is v: those are written without reading the slab.
  template <typename T, typename Busy, typename Flat>
  void for_brick_runs(uint32_t band, Busy&& busy, Flat&& flat) const {
    const BandOut& out = current_->bands[band];
    const uint32_t nx = level_.bricks[0], w = brick_[0], dx = dims_[0];
    for (uint32_t bx = 0; bx < nx;) {
      if (out.uniform[bx]) {
        flat(bx * w, std::min(dx, (bx + 1) * w), T(out.entries[bx].min));
        ++bx;
        continue;
      }
      uint32_t end = bx;
      while (end < nx && !out.uniform[end]) ++end;
      busy(bx * w, std::min(dx, end * w));
      bx = end;
    }
  }

  // Rows [y0, y1) of the band of brick row `band`.
  void band_rows(uint32_t band, uint32_t& y0, uint32_t& y1) const {
    y0 = band * brick_[1];
    y1 = std::min(dims_[1], y0 + brick_[1]);
  }

  void band_rows_read(uint32_t band, uint32_t& y0, uint32_t& y1) const;

  Dims dims_;
  bool external_ = false;
  uint32_t level_index_ = 0;
  uint32_t z_begin_ = 0, z_end_ = 0, first_layer_ = 0;
  ChildSink sink_;
  // Deferred layers (set_range) completed in this part: their partials, and the slab whose
  // chunks they belong before.
  struct Deferred {
    uint32_t index = 0, slab = 0;
    std::unique_ptr<SlabBuffer> lo, hi;
  };
  std::vector<Deferred> deferred_;
  VoxelType type_;
  size_t vs_;
  Dims brick_;
  Output& out_;
  Workspace& ws_;
  LevelBuilder* next_;
  scv::Level level_;
  BlockGrid grid_;
  std::vector<std::pair<uint32_t, uint32_t>> x_spans_;  // apron x range of each block column
  size_t slice_bytes_ = 0, partial_bytes_ = 0;
  std::vector<Layer> layers_;  // block layers touching the current slab
  std::vector<Partial> partial_pool_;  // layers continuing into the next slab (at most two)
  // Summary chunks of the layers of a slab, chunk_slots_ of chunk_bytes_.
  size_t chunk_bytes_ = 0, chunk_slots_ = 0;
  std::unique_ptr<SlabBuffer> chunk_area_;
  Dims child_dims_{};
  size_t child_slice_bytes_ = 0;
  std::unique_ptr<SlabBuffer> child_slab_;  // next level's slices [child_filled_z0_, ...)
  uint32_t child_filled_z0_ = 0;
  // A slab that does not begin the child's slab (the first of each two) leaves its child slices
  // in child_slab_ for the whole of the next slab: at 8192^2 uint8, 16 slices of 4096^2, 256 MiB.
  // With park_child_ (window_child_) they are compressed after each wave (zstd, the chunks'
  // level), their rows released, and decompressed back into place as the next slab's waves let
  // the child run: a few waves' rows are resident, not the slices. The bytes are the same.
  struct ParkedRows {
    uint32_t slot = 0, j0 = 0, j1 = 0;  // child_slab_ slice, rows [j0, j1)
    std::vector<uint8_t> packed;
  };
  bool park_child_ = false;
  std::vector<ParkedRows> parked_;
  size_t parked_restored_ = 0;  // parked_[0, parked_restored_) are back in place
  uint32_t parked_to_ = 0;      // child rows of this slab parked so far
  // The slab being processed: its slices (data null where the band tasks read their rows), the
  // bands done, the rows of releasable_ released, whether it completes the child's slab (then the
  // child's slab is begun with it and runs behind its waves) and up to where.
  Slab slab_{nullptr, 0, 0};
  const BandRows* read_ = nullptr;
  uint8_t* releasable_ = nullptr;
  bool feeds_child_ = false;
  uint32_t bands_done_ = 0, rows_released_ = 0, child_filled_to_ = 0;
  // Waves: bands per wave (all of a slab where neither chunks stream nor the child's slab is
  // released), whether the chunks of complete layers stream, whether the child's slab is released.
  uint32_t wave_bands_ = 0;
  bool stream_chunks_ = false, window_child_ = false;
  std::vector<ChunkStream> streams_;  // per layer position, for stream_chunks_
  // What two consecutive slabs hand to the writer thread, in turn: one set is written while the
  // next slab fills the other. `end`: the file offset after that slab's last piece.
  struct SlabOut {
    std::vector<BandOut> bands;
    std::vector<Bytes> packed;
    uint64_t end = 0;
  };
  SlabOut slab_out_[2];
  int slab_parity_ = 0;
  SlabOut* current_ = nullptr;  // the set of the slab being processed
  std::vector<scv::BrickEntry> bricks_;  // empty with ws_.spill: the slabs' entries went there
  std::vector<scv::BrickEntry> slab_entries_;  // with ws_.spill: the current slab's
  // Level 0 of the one-process convert in waves (Workspace::stream_top_bricks): no other level
  // appends between its begin_slab and end_slab (the levels below append in its end_slab, after
  // it), so each wave's bricks are appended when the wave ends, at the offsets the slab's end
  // would have given them, from a ring of 2 waves of payload buffers (each reused once the
  // writer has written it). Otherwise a slab's compressed bricks were held until its end, twice
  // (slab_out_): at 8192^2 a slab compresses to 100-300 MB.
  bool stream_bricks_ = false;
  struct PayloadSlot {
    Bytes bytes;
    uint64_t end = 0;  // the file offset after its last append
  };
  std::vector<PayloadSlot> ring_;
  std::vector<scv::SummaryEntry> summaries_;
  uint32_t next_z_ = 0, layers_done_ = 0;
  Range range_;
};

}  // namespace sparsecast::convert_detail
