// Zarr v2 / v3 arrays and OME-Zarr 0.4 / 0.5 multiscale groups as a SlabSource. The last three
// array axes are z, y, x (x fastest in sparsecast); leading channel and time axes are fixed by
// --channel / --timepoint. Chunks are decoded one z-row at a time (chunk depth x the full XY
// plane), in parallel, and the row is kept for the next read_slices call; the volume is never held.
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <deque>
#include <memory>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/chunk_store.hpp"
#include "io/slab_source.hpp"
#include "io/zarr_metadata.hpp"
#include "io/zarr_unit.hpp"

namespace sparsecast {
namespace {

using zarr::ArrayMeta;

// Rows larger than this are not kept: each read_slices call decodes the chunks it needs again.
constexpr uint64_t kMaxRowBytes = uint64_t(1) << 30;
// Chunks being decoded at once hold at most about this much (at least one chunk).
constexpr uint64_t kDecodeBytes = uint64_t(4) << 30;
// The shard indexes of one shard row, kept while the row is read, hold at most this much (16
// bytes per inner chunk, set by the metadata, not by the files).
constexpr uint64_t kMaxRowIndexBytes = uint64_t(1) << 30;
// Reads are started this many stored bytes (at least one chunk, at most 256 chunks) ahead of the
// decodes, so that a remote store has requests in flight while the row is decoded; two windows are
// held at once.
constexpr uint64_t kPrefetchBytes = uint64_t(64) << 20;

// A stored chunk is at most its decoded size plus what a compressor may add to incompressible
// data (zstd and deflate: well under 1/16 plus a header; blosc: 16 bytes), so a huge file named
// like a chunk is refused before it is read.
uint64_t max_stored(uint64_t decoded) { return decoded + decoded / 16 + 65536; }

uint64_t load_le(const uint8_t* p, int bytes, bool big) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= uint64_t(p[big ? bytes - 1 - i : i]) << (8 * i);
  return v;
}

// A shard file's index: (offset, nbytes) per inner chunk, in C order of the inner grid. The file
// is not kept open (a row of a 4096 x 4096 float32 level has 1,024 shards, the default limit
// of open files): each inner chunk's read opens it again.
struct Shard {
  bool missing = true;
  std::string path;
  uint64_t size = 0;
  std::vector<uint64_t> entries;
};

// One unit's read, started ahead of its decode.
struct UnitRead {
  bool fill = false;  // not stored: the fill value
  std::unique_ptr<zarr::Request> request;
  std::string what;
  bool inner = false;  // an inner chunk of a shard, of `nbytes` by its index
  uint64_t nbytes = 0;
};

class ZarrSource : public SlabSource {
 public:
  ZarrSource(std::shared_ptr<zarr::ChunkStore> store, ArrayMeta meta, VolumeInfo info, std::vector<uint64_t> position, int ax_x, int ax_y, int ax_z,
             nlohmann::json metadata, std::string description, std::vector<ChannelDisplay> channels)
      : store_(std::move(store)), m_(std::move(meta)), info_(info), pos_(std::move(position)), ax_x_(ax_x), ax_y_(ax_y), ax_z_(ax_z),
        meta_(std::move(metadata)), description_(std::move(description)), channels_(std::move(channels)) {
    // The fill value as a sample of the stored type (little-endian), then as a voxel.
    uint8_t sample[8] = {};
    const double f = m_.fill;
    switch (m_.format.type) {
      case SampleType::U8: sample[0] = uint8_t(f); break;
      case SampleType::I8: sample[0] = uint8_t(int8_t(f)); break;
      case SampleType::U16: { const uint16_t v = uint16_t(f); std::memcpy(sample, &v, 2); break; }
      case SampleType::I16: { const int16_t v = int16_t(f); std::memcpy(sample, &v, 2); break; }
      case SampleType::U32: { const uint32_t v = uint32_t(f); std::memcpy(sample, &v, 4); break; }
      case SampleType::I32: { const int32_t v = int32_t(f); std::memcpy(sample, &v, 4); break; }
      case SampleType::F32: { const float v = float(f); std::memcpy(sample, &v, 4); break; }  // NaN/Inf stay
      case SampleType::F64: std::memcpy(sample, &f, 8); break;
    }
    fill_.resize(voxel_size(info_.type));
    convert_samples(SampleFormat{m_.format.type, false}, sample, 1, fill_.data());
    fill_zero_ = std::all_of(fill_.begin(), fill_.end(), [](uint8_t b) { return b == 0; });
    unit_z_ = ax_z_ >= 0 ? m_.unit[ax_z_] : 1;
    unit_bytes_ = m_.unit_elements() * sample_size(m_.format.type);
    axes_ = zarr::unit_axes(m_, pos_, ax_x_, ax_y_, ax_z_);
  }

  const VolumeInfo& info() const override { return info_; }
  std::string description() const override { return description_; }
  nlohmann::json metadata() const override { return meta_; }
  uint32_t channel_count() const override { return uint32_t(channels_.size()); }
  std::vector<ChannelDisplay> channel_display() const override { return channels_; }

  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    if (uint64_t(z) + count > info_.dims[2]) throw Error("internal error: read past the last slice");
    const size_t slice = size_t(info_.dims[0]) * info_.dims[1] * voxel_size(info_.type);
    while (count > 0) {
      const uint64_t row = z / unit_z_;
      const uint64_t z0 = row * unit_z_, z1 = std::min<uint64_t>(z0 + unit_z_, info_.dims[2]);
      const uint32_t n = uint32_t(std::min<uint64_t>(count, z1 - z));
      // (z1 - z0) * slice is at most the volume's bytes, which open checked against 2^62.
      if ((z1 - z0) * slice <= kMaxRowBytes) {
        if (row != cached_row_) {
          cached_row_ = UINT64_MAX;  // not valid until decoded whole
          row_.resize((z1 - z0) * slice);
          decode_row(row, z0, z1, row_.data());
          cached_row_ = row;
        }
        std::memcpy(dst, row_.data() + (z - z0) * slice, n * slice);
      } else {
        decode_row(row, z, z + n, dst);
      }
      dst += n * slice;
      z += n;
      count -= n;
    }
  }

 private:
  // Slices [zlo, zhi) of chunk row `row` into dst ((zhi - zlo) slices, x fastest).
  void decode_row(uint64_t row, uint64_t zlo, uint64_t zhi, uint8_t* dst) {
    const uint64_t ux = m_.unit[ax_x_], uy = m_.unit[ax_y_];
    const uint64_t nx = checked::ceil_div(uint64_t(info_.dims[0]), ux), ny = checked::ceil_div(uint64_t(info_.dims[1]), uy);
    if (m_.sharded) load_shards(row, nx, ny);
    // Each task holds one stored and one decoded chunk: as many at once as fit kDecodeBytes.
    const int threads = int(std::clamp<uint64_t>(kDecodeBytes / (2 * unit_bytes_), 1,
                                                 uint64_t(tbb::this_task_arena::max_concurrency())));
    tbb::task_arena arena(threads);
    const uint64_t total = nx * ny;
    const uint64_t window = std::clamp<uint64_t>(kPrefetchBytes / max_stored(unit_bytes_), 1, 256);
    // Started a window ahead; the handles left when a decode throws are dropped, which cancels them.
    std::vector<UnitRead> reads(total);
    // Window b's units, whose reads have been started, decoded in parallel.
    const auto decode_window = [&](uint64_t b) {
      arena.execute([&] {
        tbb::parallel_for(b * window, std::min(total, (b + 1) * window), [&](uint64_t k) {
          decode_unit(row, k / nx, k % nx, zlo, zhi, dst, reads[k]);
          reads[k] = {};
        });
      });
    };
    if (m_.sharded) {
      const auto start = [&](uint64_t b) {
        for (uint64_t k = b * window; k < std::min(total, (b + 1) * window); ++k)
          reads[k] = start_unit(unit_index(row, k / nx, k % nx));
      };
      start(0);
      for (uint64_t b = 0; b * window < total; ++b) {
        if ((b + 1) * window < total) start(b + 1);
        decode_window(b);
      }
      return;
    }
    // Unsharded: the reads run on past the row's end into the next rows (a reader of consecutive
    // rows -- convert, the index build -- keeps the store busy while a row is decoded and between
    // rows); two windows ahead at most, in the order the units are decoded.
    const uint64_t rows = ax_z_ >= 0 ? checked::ceil_div(uint64_t(info_.dims[2]), unit_z_) : 1;
    const uint64_t first = row * total, end = rows * total;
    if (ahead_.empty() || ahead_.front().first != first) ahead_.clear(), next_ahead_ = first;
    const auto top_up = [&](uint64_t upto) {
      for (; next_ahead_ < std::min(end, upto); ++next_ahead_)
        ahead_.emplace_back(next_ahead_, start_unit(unit_index(next_ahead_ / total, next_ahead_ % total / nx,
                                                               next_ahead_ % nx)));
    };
    try {
      for (uint64_t b = 0; b * window < total; ++b) {
        top_up(first + (b + 2) * window);
        for (uint64_t k = b * window; k < std::min(total, (b + 1) * window); ++k) {
          reads[k] = std::move(ahead_.front().second);
          ahead_.pop_front();
        }
        decode_window(b);
      }
    } catch (...) {
      ahead_.clear();  // cancelled
      throw;
    }
  }

  std::vector<uint64_t> unit_index(uint64_t row, uint64_t iy, uint64_t ix) const {
    std::vector<uint64_t> u(m_.ndim());
    for (size_t k = 0; k < m_.ndim(); ++k) u[k] = pos_[k] / m_.unit[k];
    u[ax_x_] = ix;
    u[ax_y_] = iy;
    if (ax_z_ >= 0) u[ax_z_] = row;
    return u;
  }

  // The shard indexes of the shards that chunk row `row` passes through, kept while the row stays
  // inside the same shard row.
  void load_shards(uint64_t row, uint64_t nx, uint64_t ny) {
    const uint64_t shard_row = ax_z_ >= 0 ? row / m_.ratio[ax_z_] : 0;
    if (shard_row == shard_row_) return;
    shards_.clear();
    shard_row_ = UINT64_MAX;
    const uint64_t sx = checked::ceil_div(nx, m_.ratio[ax_x_]), sy = checked::ceil_div(ny, m_.ratio[ax_y_]);
    uint64_t inner = 1;
    for (uint64_t r : m_.ratio) inner *= r;  // bounded by kMaxShardIndexBytes / 16 (checked at open)
    // sx * sy <= W * H and inner * 16 <= 256 MiB: the product fits 64 bits.
    if (sx * sy * inner * 16 > kMaxRowIndexBytes)
      throw Error("'" + m_.dir + "': the shard indexes of one row of shards would take " +
                  std::to_string(sx * sy * inner * 16) + " bytes (" + std::to_string(sx * sy) + " shards of " +
                  std::to_string(inner) + " inner chunks), more than 1 GiB");
    shards_.resize(sx * sy);
    std::vector<std::unique_ptr<zarr::Request>> reads(sx * sy);
    std::vector<std::string> keys(sx * sy);
    for (uint64_t k = 0; k < sx * sy; ++k) {
      std::vector<uint64_t> s = unit_index(row, (k / sx) * m_.ratio[ax_y_], (k % sx) * m_.ratio[ax_x_]);
      for (size_t a = 0; a < m_.ndim(); ++a) s[a] /= m_.ratio[a];
      keys[k] = m_.chunk_key(s);
      reads[k] = store_->submit(index_request(keys[k]));
    }
    tbb::parallel_for(uint64_t(0), sx * sy, [&](uint64_t k) { shards_[k] = load_shard(keys[k], *reads[k]); });
    shard_row_ = shard_row;
  }

  uint64_t inner_count() const {
    uint64_t inner = 1;
    for (uint64_t r : m_.ratio) inner *= r;  // bounded by kMaxShardIndexBytes / 16 (checked at open)
    return inner;
  }
  uint64_t index_bytes() const { return inner_count() * 16 + (m_.index_crc32c ? 4 : 0); }

  zarr::ReadRequest index_request(const std::string& key) const {
    zarr::ReadRequest r;
    r.key = store_->join(m_.dir, key);
    r.what = "'" + r.key + "' (shard " + key + ")";
    r.offset = 0;
    r.length = index_bytes();
    r.suffix = !m_.index_at_start;
    r.max_bytes = r.length;
    return r;
  }

  std::unique_ptr<Shard> load_shard(const std::string& key, zarr::Request& read) const {
    auto shard = std::make_unique<Shard>();
    const std::string path = store_->join(m_.dir, key);
    const std::string what = "'" + path + "' (shard " + key + ")";
    zarr::ReadResult res = read.wait();
    if (res.missing) return shard;
    shard->missing = false;
    shard->path = path;
    shard->size = res.object_size;
    const uint64_t inner = inner_count(), index_bytes = this->index_bytes();
    if (index_bytes > shard->size)
      throw Error(what + " is " + std::to_string(shard->size) + " bytes, smaller than its index of " +
                  std::to_string(index_bytes) + " bytes");
    if (res.bytes.size() != index_bytes) throw Error(what + " is truncated or unreadable");
    const std::vector<uint8_t>& index = res.bytes;
    if (m_.index_crc32c) {
      const uint32_t stored = uint32_t(load_le(index.data() + inner * 16, 4, false));
      if (zarr::crc32c(index.data(), inner * 16) != stored)
        throw Error(what + ": the shard index fails its CRC-32C check (corrupt shard)");
    }
    shard->entries.resize(inner * 2);
    for (uint64_t i = 0; i < inner * 2; ++i) shard->entries[i] = load_le(&index[i * 8], 8, m_.index_big_endian);
    return shard;
  }

  // Starts the read of the stored bytes of unit u (nothing for a unit not stored: the fill value).
  UnitRead start_unit(const std::vector<uint64_t>& u) const {
    UnitRead out;
    zarr::ReadRequest r;
    if (!m_.sharded) {
      const std::string key = m_.chunk_key(u);
      r.key = store_->join(m_.dir, key);
      out.what = r.what = "'" + r.key + "' (chunk " + key + ")";
      r.max_bytes = max_stored(unit_bytes_);
      r.cache = false;  // decoded once, a row at a time
      r.limit_text = "any encoding of the chunk's " + std::to_string(unit_bytes_);
      out.request = store_->submit(std::move(r));
      return out;
    }
    std::vector<uint64_t> s(m_.ndim()), inner_key(m_.ndim());
    uint64_t inner = 0;
    for (size_t a = 0; a < m_.ndim(); ++a) {
      s[a] = u[a] / m_.ratio[a];
      inner_key[a] = u[a] % m_.ratio[a];
      inner = inner * m_.ratio[a] + inner_key[a];
    }
    const uint64_t sx = checked::ceil_div(checked::ceil_div(uint64_t(info_.dims[0]), m_.unit[ax_x_]), m_.ratio[ax_x_]);
    const Shard& shard = *shards_[s[ax_y_] * sx + s[ax_x_]];
    const std::string key = m_.chunk_key(s);
    out.what = "'" + store_->join(m_.dir, key) + "' (inner chunk " + zarr::ArrayMeta{}.chunk_key(inner_key) +
               " of shard " + key + ")";
    out.fill = true;
    if (shard.missing) return out;
    const uint64_t offset = shard.entries[inner * 2], nbytes = shard.entries[inner * 2 + 1];
    if (offset == UINT64_MAX && nbytes == UINT64_MAX) return out;  // an empty inner chunk
    const std::string& what = out.what;
    if (!checked::within(offset, nbytes, shard.size))
      throw Error(what + " at offset " + std::to_string(offset) + " (" + std::to_string(nbytes) +
                  " bytes) lies beyond the shard's " + std::to_string(shard.size) + " bytes");
    if (nbytes > max_stored(unit_bytes_))
      throw Error(what + " is " + std::to_string(nbytes) + " bytes, more than any encoding of the chunk's " +
                  std::to_string(unit_bytes_));
    out.fill = false;
    out.inner = true;
    out.nbytes = nbytes;
    r.key = shard.path;
    r.what = what;
    r.offset = offset;
    r.length = nbytes;
    r.max_bytes = nbytes;
    out.request = store_->submit(std::move(r));
    return out;
  }

  // The stored bytes of a unit into `blob`; false when it is not stored (fill value).
  bool finish_unit(UnitRead& read, std::vector<uint8_t>& blob) const {
    if (read.fill) return false;
    zarr::ReadResult res = read.request->wait();
    read.request.reset();
    // Gone or replaced since its index was read: a truncated shard, not a missing one.
    if (read.inner && (res.missing || res.bytes.size() != read.nbytes))
      throw Error(read.what + " is truncated or unreadable (the shard changed while it was read)");
    if (res.missing) return false;
    blob = std::move(res.bytes);
    return true;
  }

  void decode_unit(uint64_t row, uint64_t iy, uint64_t ix, uint64_t zlo, uint64_t zhi, uint8_t* dst,
                   UnitRead& read) const {
    const uint64_t W = info_.dims[0], H = info_.dims[1];
    const uint64_t x0 = ix * m_.unit[ax_x_], x1 = std::min(W, x0 + m_.unit[ax_x_]);
    const uint64_t y0 = iy * m_.unit[ax_y_], y1 = std::min(H, y0 + m_.unit[ax_y_]);
    const uint64_t uz0 = row * unit_z_;
    const size_t vsize = fill_.size(), nxv = size_t(x1 - x0);
    const auto out = [&](uint64_t z, uint64_t y) { return dst + (((z - zlo) * H + y) * W + x0) * vsize; };
    std::vector<uint8_t> blob;
    const std::string& what = read.what;
    if (!finish_unit(read, blob)) {
      for (uint64_t z = zlo; z < zhi; ++z)
        for (uint64_t y = y0; y < y1; ++y) {
          uint8_t* p = out(z, y);
          if (fill_zero_) std::memset(p, 0, nxv * vsize);
          else for (size_t i = 0; i < nxv; ++i) std::memcpy(p + i * vsize, fill_.data(), vsize);
        }
      return;
    }
    zarr::UnitBox box;
    box.nx = nxv, box.ny = y1 - y0, box.z0 = zlo - uz0, box.nz = zhi - zlo;
    box.dst = out(zlo, y0);
    box.row_voxels = W, box.rows_per_slice = H;
    zarr::decode_unit(m_, axes_, vsize, std::move(blob), what, box);
  }

  std::shared_ptr<zarr::ChunkStore> store_;
  ArrayMeta m_;
  VolumeInfo info_;
  std::vector<uint64_t> pos_;  // per axis: the index of a leading axis (channel, time), else 0
  int ax_x_, ax_y_, ax_z_;     // ax_z_ < 0 for a 2D array
  nlohmann::json meta_;
  std::string description_;
  std::vector<ChannelDisplay> channels_;  // the c axis (one entry without one)
  std::vector<uint8_t> fill_;
  bool fill_zero_ = true;
  uint64_t unit_z_ = 1, unit_bytes_ = 0;
  zarr::UnitAxes axes_;
  uint64_t cached_row_ = UINT64_MAX;
  std::vector<uint8_t> row_;
  uint64_t shard_row_ = UINT64_MAX;
  std::vector<std::unique_ptr<Shard>> shards_;
  // Reads started ahead (unsharded arrays): (row * units per row + unit, its read), in order, and
  // the next unit to start.
  std::deque<std::pair<uint64_t, UnitRead>> ahead_;
  uint64_t next_ahead_ = 0;
};

}  // namespace

// The source for an array, its axes and the multiscale it belongs to (zarr_open.cpp).
std::unique_ptr<SlabSource> make_zarr_source(std::shared_ptr<zarr::ChunkStore> store, zarr::ArrayMeta meta, VolumeInfo info, std::vector<uint64_t> position,
                                             int ax_x, int ax_y, int ax_z, nlohmann::json metadata,
                                             std::string description, std::vector<ChannelDisplay> channels) {
  return std::make_unique<ZarrSource>(std::move(store), std::move(meta), info, std::move(position), ax_x, ax_y, ax_z,
                                      std::move(metadata), std::move(description), std::move(channels));
}

}  // namespace sparsecast
