// Zarr v2 / v3 arrays and OME-Zarr 0.4 / 0.5 multiscale groups as a SlabSource. The last three
// array axes are z, y, x (x fastest in sparsecast); leading channel and time axes are fixed by
// --channel / --timepoint. Chunks are decoded one z-row at a time (chunk depth x the full XY
// plane), in parallel, and the row is kept for the next read_slices call; the volume is never held.
#include <fcntl.h>
#include <sys/stat.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "io/zarr_metadata.hpp"

namespace sparsecast {
namespace {

namespace fs = std::filesystem;
using zarr::ArrayMeta;

// Rows larger than this are not kept: each read_slices call decodes the chunks it needs again.
constexpr uint64_t kMaxRowBytes = uint64_t(1) << 30;
// Chunks being decoded at once hold at most about this much (at least one chunk).
constexpr uint64_t kDecodeBytes = uint64_t(4) << 30;
// The shard indexes of one shard row, kept while the row is read, hold at most this much (16
// bytes per inner chunk, set by the metadata, not by the files).
constexpr uint64_t kMaxRowIndexBytes = uint64_t(1) << 30;

// A stored chunk is at most its decoded size plus what a compressor may add to incompressible
// data (zstd and deflate: well under 1/16 plus a header; blosc: 16 bytes), so a huge file named
// like a chunk is refused before it is read.
uint64_t max_stored(uint64_t decoded) { return decoded + decoded / 16 + 65536; }

struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

void pread_all(int fd, uint8_t* dst, uint64_t size, uint64_t offset, const std::string& what) {
  for (uint64_t done = 0; done < size;) {
    const ssize_t n = ::pread(fd, dst + done, size - done, off_t(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(what + " is truncated or unreadable");
    done += uint64_t(n);
  }
}

// Opens `path` for reading: false when it does not exist (a missing chunk is the fill value).
bool open_stored(const std::string& path, Fd& f, uint64_t& size, const std::string& what) {
  // O_NONBLOCK: a FIFO named like a chunk must not block the open; it is refused below.
  f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (f.fd < 0) {
    if (errno == ENOENT || errno == ENOTDIR) return false;
    throw Error(what + " cannot be opened: " + std::strerror(errno));
  }
  struct stat st {};
  if (::fstat(f.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw Error(what + " is not a regular file");
  size = uint64_t(st.st_size);
  return true;
}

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

class ZarrSource : public SlabSource {
 public:
  ZarrSource(ArrayMeta meta, VolumeInfo info, std::vector<uint64_t> position, int ax_x, int ax_y, int ax_z,
             nlohmann::json metadata, std::string description, std::vector<ChannelDisplay> channels)
      : m_(std::move(meta)), info_(info), pos_(std::move(position)), ax_x_(ax_x), ax_y_(ax_y), ax_z_(ax_z),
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
    for (size_t k = 0; k < m_.ndim(); ++k)
      if (int(k) != ax_x_ && int(k) != ax_y_ && int(k) != ax_z_) base_ += (pos_[k] % m_.unit[k]) * m_.strides[k];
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
    arena.execute([&] {
      tbb::parallel_for(uint64_t(0), nx * ny, [&](uint64_t k) { decode_unit(row, k / nx, k % nx, zlo, zhi, dst); });
    });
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
    tbb::parallel_for(uint64_t(0), sx * sy, [&](uint64_t k) {
      std::vector<uint64_t> s = unit_index(row, (k / sx) * m_.ratio[ax_y_], (k % sx) * m_.ratio[ax_x_]);
      for (size_t a = 0; a < m_.ndim(); ++a) s[a] /= m_.ratio[a];
      shards_[k] = load_shard(m_.chunk_key(s));
    });
    shard_row_ = shard_row;
  }

  std::unique_ptr<Shard> load_shard(const std::string& key) const {
    auto shard = std::make_unique<Shard>();
    const std::string path = (fs::path(m_.dir) / key).string();
    const std::string what = "'" + path + "' (shard " + key + ")";
    Fd file;
    if (!open_stored(path, file, shard->size, what)) return shard;
    shard->missing = false;
    shard->path = path;
    uint64_t inner = 1;
    for (uint64_t r : m_.ratio) inner *= r;  // bounded by kMaxShardIndexBytes / 16 (checked at open)
    const uint64_t index_bytes = inner * 16 + (m_.index_crc32c ? 4 : 0);
    if (index_bytes > shard->size)
      throw Error(what + " is " + std::to_string(shard->size) + " bytes, smaller than its index of " +
                  std::to_string(index_bytes) + " bytes");
    std::vector<uint8_t> index(index_bytes);
    pread_all(file.fd, index.data(), index_bytes, m_.index_at_start ? 0 : shard->size - index_bytes, what);
    if (m_.index_crc32c) {
      const uint32_t stored = uint32_t(load_le(index.data() + inner * 16, 4, false));
      if (zarr::crc32c(index.data(), inner * 16) != stored)
        throw Error(what + ": the shard index fails its CRC-32C check (corrupt shard)");
    }
    shard->entries.resize(inner * 2);
    for (uint64_t i = 0; i < inner * 2; ++i) shard->entries[i] = load_le(&index[i * 8], 8, m_.index_big_endian);
    return shard;
  }

  // Reads the stored bytes of unit u into `blob`; false when the unit is not stored (fill value).
  bool fetch(const std::vector<uint64_t>& u, std::vector<uint8_t>& blob, std::string& what) const {
    if (!m_.sharded) {
      const std::string key = m_.chunk_key(u);
      const std::string path = (fs::path(m_.dir) / key).string();
      what = "'" + path + "' (chunk " + key + ")";
      Fd f;
      uint64_t size = 0;
      if (!open_stored(path, f, size, what)) return false;
      if (size > max_stored(unit_bytes_))
        throw Error(what + " is " + std::to_string(size) + " bytes, more than any encoding of the chunk's " +
                    std::to_string(unit_bytes_));
      blob.resize(size);
      pread_all(f.fd, blob.data(), size, 0, what);
      return true;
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
    what = "'" + (fs::path(m_.dir) / key).string() + "' (inner chunk " + zarr::ArrayMeta{}.chunk_key(inner_key) +
           " of shard " + key + ")";
    if (shard.missing) return false;
    const uint64_t offset = shard.entries[inner * 2], nbytes = shard.entries[inner * 2 + 1];
    if (offset == UINT64_MAX && nbytes == UINT64_MAX) return false;  // an empty inner chunk
    if (!checked::within(offset, nbytes, shard.size))
      throw Error(what + " at offset " + std::to_string(offset) + " (" + std::to_string(nbytes) +
                  " bytes) lies beyond the shard's " + std::to_string(shard.size) + " bytes");
    if (nbytes > max_stored(unit_bytes_))
      throw Error(what + " is " + std::to_string(nbytes) + " bytes, more than any encoding of the chunk's " +
                  std::to_string(unit_bytes_));
    blob.resize(nbytes);
    Fd file;
    uint64_t size = 0;
    // Gone or replaced since its index was read: a truncated shard, not a missing one.
    if (!open_stored(shard.path, file, size, what) || size < offset + nbytes)
      throw Error(what + " is truncated or unreadable (the shard changed while it was read)");
    pread_all(file.fd, blob.data(), nbytes, offset, what);
    return true;
  }

  void decode_unit(uint64_t row, uint64_t iy, uint64_t ix, uint64_t zlo, uint64_t zhi, uint8_t* dst) const {
    const std::vector<uint64_t> u = unit_index(row, iy, ix);
    const uint64_t W = info_.dims[0], H = info_.dims[1];
    const uint64_t x0 = ix * m_.unit[ax_x_], x1 = std::min(W, x0 + m_.unit[ax_x_]);
    const uint64_t y0 = iy * m_.unit[ax_y_], y1 = std::min(H, y0 + m_.unit[ax_y_]);
    const uint64_t uz0 = row * unit_z_;
    const size_t vsize = fill_.size(), nxv = size_t(x1 - x0);
    const auto out = [&](uint64_t z, uint64_t y) { return dst + (((z - zlo) * H + y) * W + x0) * vsize; };
    std::vector<uint8_t> blob;
    std::string what;
    if (!fetch(u, blob, what)) {
      for (uint64_t z = zlo; z < zhi; ++z)
        for (uint64_t y = y0; y < y1; ++y) {
          uint8_t* p = out(z, y);
          if (fill_zero_) std::memset(p, 0, nxv * vsize);
          else for (size_t i = 0; i < nxv; ++i) std::memcpy(p + i * vsize, fill_.data(), vsize);
        }
      return;
    }
    size_t size = blob.size();
    if (m_.unit_crc32c) {
      if (size < 4) throw Error(what + " is too short for its CRC-32C");
      size -= 4;
      if (zarr::crc32c(blob.data(), size) != uint32_t(load_le(blob.data() + size, 4, false)))
        throw Error(what + " fails its CRC-32C check (corrupt chunk)");
    }
    // Uninitialised: decode_chunk writes every byte or throws.
    std::unique_ptr<uint8_t[]> decoded(new uint8_t[unit_bytes_]);
    zarr::decode_chunk(m_.codec, blob.data(), size, decoded.get(), unit_bytes_, what);
    blob = {};
    const size_t ss = sample_size(m_.format.type);
    const uint64_t sx = m_.strides[ax_x_], sy = m_.strides[ax_y_], sz = ax_z_ >= 0 ? m_.strides[ax_z_] : 0;
    std::vector<uint8_t> line(sx == 1 ? 0 : nxv * ss);
    for (uint64_t z = zlo; z < zhi; ++z)
      for (uint64_t y = y0; y < y1; ++y) {
        // Every element index is < unit_elements: each coordinate is below the unit's extent.
        const uint64_t first = base_ + (z - uz0) * sz + (y - y0) * sy;
        const uint8_t* src = decoded.get() + first * ss;
        if (sx != 1) {
          for (size_t i = 0; i < nxv; ++i) std::memcpy(&line[i * ss], decoded.get() + (first + i * sx) * ss, ss);
          src = line.data();
        }
        convert_samples(m_.format, src, nxv, out(z, y));
      }
  }

  ArrayMeta m_;
  VolumeInfo info_;
  std::vector<uint64_t> pos_;  // per axis: the index of a leading axis (channel, time), else 0
  int ax_x_, ax_y_, ax_z_;     // ax_z_ < 0 for a 2D array
  nlohmann::json meta_;
  std::string description_;
  std::vector<ChannelDisplay> channels_;  // the c axis (one entry without one)
  std::vector<uint8_t> fill_;
  bool fill_zero_ = true;
  uint64_t unit_z_ = 1, unit_bytes_ = 0, base_ = 0;
  uint64_t cached_row_ = UINT64_MAX;
  std::vector<uint8_t> row_;
  uint64_t shard_row_ = UINT64_MAX;
  std::vector<std::unique_ptr<Shard>> shards_;
};

}  // namespace

// The source for an array, its axes and the multiscale it belongs to (zarr_open.cpp).
std::unique_ptr<SlabSource> make_zarr_source(zarr::ArrayMeta meta, VolumeInfo info, std::vector<uint64_t> position,
                                             int ax_x, int ax_y, int ax_z, nlohmann::json metadata,
                                             std::string description, std::vector<ChannelDisplay> channels) {
  return std::make_unique<ZarrSource>(std::move(meta), info, std::move(position), ax_x, ax_y, ax_z,
                                      std::move(metadata), std::move(description), std::move(channels));
}

}  // namespace sparsecast
