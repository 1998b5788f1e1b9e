#include "convert/brick_converter.hpp"

#include <tbb/parallel_for.h>
#include <zstd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <deque>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <type_traits>
#include <vector>

#include "core/atomic_file.hpp"
#include "core/block_grid.hpp"
#include "core/error.hpp"
#include "io/scv_format.hpp"

namespace sparsecast {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Appends to the output file, tracking the offset.
class Output {
 public:
  explicit Output(const std::string& path) : file_(path) {
    const uint8_t zeros[scv::kHeaderBytes] = {};
    file_.write(zeros, sizeof zeros);  // placeholder, rewritten at the end
    offset_ = sizeof zeros;
  }
  uint64_t append(const void* data, size_t bytes) {
    const uint64_t at = offset_;
    file_.write(data, bytes);
    offset_ += bytes;
    return at;
  }
  uint64_t offset() const { return offset_; }
  AtomicFile& file() { return file_; }

 private:
  AtomicFile file_;
  uint64_t offset_ = 0;
};

std::vector<uint8_t> compress(const void* data, size_t bytes, int level) {
  std::vector<uint8_t> out(ZSTD_compressBound(bytes));
  const size_t n = ZSTD_compress(out.data(), out.size(), data, bytes, level);
  if (ZSTD_isError(n)) throw Error(std::string("zstd compression failed: ") + ZSTD_getErrorName(n));
  out.resize(n);
  return out;
}

// Range of finite values of a run of voxels; any non-finite voxel makes it (-inf, +inf).
struct Range {
  double lo = kInf, hi = -kInf;
  bool non_finite = false;
  void add(double v) {
    if (!std::isfinite(v)) {
      non_finite = true;
      return;
    }
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  void merge(const Range& r) {
    lo = std::min(lo, r.lo);
    hi = std::max(hi, r.hi);
    non_finite |= r.non_finite;
  }
  double min() const { return non_finite ? -kInf : lo; }
  double max() const { return non_finite ? kInf : hi; }
};

// Calls f(T{}) with T the C++ type of the voxel type, so that hot loops are compiled per type.
template <typename F>
void dispatch(VoxelType type, F&& f) {
  switch (type) {
    case VoxelType::UInt8: f(uint8_t{}); break;
    case VoxelType::UInt16: f(uint16_t{}); break;
    case VoxelType::Int16: f(int16_t{}); break;
    case VoxelType::Float32: f(float{}); break;
  }
}

// Range of n consecutive voxels of type T at p (unaligned bytes).
template <typename T>
Range range_of(const uint8_t* p, size_t n) {
  Range r;
  if constexpr (std::is_floating_point_v<T>) {
    for (size_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      r.add(double(v));
    }
  } else {
    T lo = std::numeric_limits<T>::max(), hi = std::numeric_limits<T>::lowest();
    for (size_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    if (n) r.lo = double(lo), r.hi = double(hi);
  }
  return r;
}

template <typename T>
double load(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return double(v);
}

void store_voxel(VoxelType type, uint8_t* p, double v) {
  switch (type) {
    case VoxelType::UInt8: *p = uint8_t(std::lround(v)); break;
    case VoxelType::UInt16: { const uint16_t q = uint16_t(std::lround(v)); std::memcpy(p, &q, 2); break; }
    case VoxelType::Int16: { const int16_t q = int16_t(std::lround(v)); std::memcpy(p, &q, 2); break; }
    case VoxelType::Float32: { const float q = float(v); std::memcpy(p, &q, 4); break; }
  }
}

// One pyramid level: receives its slices in order, writes its bricks and block summaries, and
// feeds every second slice pair, downsampled, to the next level.
class LevelBuilder {
 public:
  LevelBuilder(uint32_t index, const Dims& dims, VoxelType type, Output& out, int zstd_level,
               LevelBuilder* next)
      : index_(index), dims_(dims), type_(type), vs_(voxel_size(type)),
        brick_(scv::brick_shape_for(type)), out_(out), zstd_level_(zstd_level), next_(next) {
    grid_ = make_block_grid(dims, scv::kSummaryBlock);
    for (uint32_t bx = 0; bx < grid_.map[0]; ++bx) {
      uint32_t x0, x1;
      grid_.apron_range(0, bx, x0, x1);
      x_spans_.push_back({x0, x1});
    }
    for (int a = 0; a < 3; ++a) {
      level_.dims[a] = dims[a];
      level_.bricks[a] = (dims[a] + brick_[a] - 1) / brick_[a];
      level_.blocks[a] = grid_.map[a];
    }
    slice_bytes_ = size_t(dims[0]) * dims[1] * vs_;
    slab_.resize(slice_bytes_ * brick_[2]);
    bricks_.resize(level_.brick_count());
    summaries_.resize(level_.blocks[2]);
  }

  void push_slice(const uint8_t* slice) {
    const uint32_t z = next_z_++;
    std::memcpy(slab_.data() + size_t(z % brick_[2]) * slice_bytes_, slice, slice_bytes_);
    summarise_slice(z, slice);
    if ((z + 1) % brick_[2] == 0 || z + 1 == dims_[2]) flush_bricks(z / brick_[2], z % brick_[2] + 1);
    if (next_) feed_next(z, slice);
  }

  void write_indexes() {
    std::vector<uint8_t> bytes(bricks_.size() * scv::kBrickEntryBytes);
    for (size_t i = 0; i < bricks_.size(); ++i) {
      uint8_t* p = &bytes[i * scv::kBrickEntryBytes];
      scv::put<uint64_t>(p, bricks_[i].offset);
      scv::put<uint32_t>(p + 8, bricks_[i].bytes);
      scv::put<uint32_t>(p + 12, bricks_[i].crc);
      scv::put<double>(p + 16, bricks_[i].min);
      scv::put<double>(p + 24, bricks_[i].max);
    }
    level_.brick_index_offset = out_.append(bytes.data(), bytes.size());
    bytes.assign(summaries_.size() * scv::kSummaryEntryBytes, 0);
    for (size_t i = 0; i < summaries_.size(); ++i) {
      uint8_t* p = &bytes[i * scv::kSummaryEntryBytes];
      scv::put<uint64_t>(p, summaries_[i].offset);
      scv::put<uint32_t>(p + 8, summaries_[i].bytes);
      scv::put<uint32_t>(p + 12, summaries_[i].crc);
    }
    level_.summary_index_offset = out_.append(bytes.data(), bytes.size());
  }

  const scv::Level& level() const { return level_; }
  const std::vector<scv::BrickEntry>& bricks() const { return bricks_; }
  const Range& value_range() const { return range_; }
  bool complete() const { return next_z_ == dims_[2] && layers_done_ == level_.blocks[2]; }

 private:
  // Inclusive voxel range of block b on axis a with its one-voxel apron: the renderer's rule.
  void apron(int a, uint32_t b, uint32_t& first, uint32_t& last) const { grid_.apron_range(a, b, first, last); }

  void summarise_slice(uint32_t z, const uint8_t* slice) {
    const uint32_t bx_count = level_.blocks[0], by_count = level_.blocks[1];
    // Per row, the range of each block column's x span (with apron); then per block, the rows of
    // its y span (with apron). Both loops are spread over the cores with TBB.
    std::vector<Range> rows(size_t(dims_[1]) * bx_count);
    dispatch(type_, [&](auto tag) {
      using T = decltype(tag);
      tbb::parallel_for(uint32_t(0), dims_[1], [&](uint32_t y) {
        for (uint32_t bx = 0; bx < bx_count; ++bx) {
          const auto [x0, x1] = x_spans_[bx];
          rows[size_t(y) * bx_count + bx] = range_of<T>(slice + (size_t(y) * dims_[0] + x0) * vs_, x1 - x0 + 1);
        }
      });
    });
    std::vector<Range> ranges(size_t(bx_count) * by_count);
    tbb::parallel_for(uint32_t(0), by_count, [&](uint32_t by) {
      uint32_t y0, y1;
      apron(1, by, y0, y1);
      Range* out = &ranges[size_t(by) * bx_count];
      for (uint32_t y = y0; y <= y1; ++y) {
        const Range* in = &rows[size_t(y) * bx_count];
        for (uint32_t bx = 0; bx < bx_count; ++bx) out[bx].merge(in[bx]);
      }
    });
    window_.push_back({z, std::move(ranges)});
    // Emit every block layer whose last apron slice this is.
    while (layers_done_ < level_.blocks[2]) {
      uint32_t z0, z1;
      apron(2, layers_done_, z0, z1);
      if (z1 != z) break;
      emit_layer(layers_done_, z0, z1);
      ++layers_done_;
      if (layers_done_ < level_.blocks[2]) {
        uint32_t nz0, nz1;
        apron(2, layers_done_, nz0, nz1);
        while (!window_.empty() && window_.front().z < nz0) window_.pop_front();
      }
    }
  }

  void emit_layer(uint32_t layer, uint32_t z0, uint32_t z1) {
    const size_t n = size_t(level_.blocks[0]) * level_.blocks[1];
    std::vector<Range> merged(n);
    for (const auto& s : window_)
      if (s.z >= z0 && s.z <= z1)
        for (size_t i = 0; i < n; ++i) merged[i].merge(s.ranges[i]);
    std::vector<uint8_t> chunk(n * 2 * vs_);
    for (size_t i = 0; i < n; ++i) {
      store_voxel(type_, &chunk[(2 * i) * vs_], merged[i].min());
      store_voxel(type_, &chunk[(2 * i + 1) * vs_], merged[i].max());
    }
    const auto packed = compress(chunk.data(), chunk.size(), zstd_level_);
    scv::SummaryEntry& e = summaries_[layer];
    e.crc = scv::crc32(chunk.data(), chunk.size());
    e.bytes = uint32_t(packed.size());
    e.offset = out_.append(packed.data(), packed.size());
  }

  void flush_bricks(uint32_t bz, uint32_t depth) {
    const uint32_t nx = level_.bricks[0], ny = level_.bricks[1];
    struct Done {
      std::vector<uint8_t> payload;
      scv::BrickEntry entry;
      Range range;
      uint64_t raw = 0;
    };
    std::vector<Done> done(size_t(nx) * ny);
    tbb::parallel_for(size_t(0), done.size(), [&](size_t i) {
      const uint32_t bx = uint32_t(i % nx), by = uint32_t(i / nx);
      const uint32_t x0 = bx * brick_[0], y0 = by * brick_[1];
      const uint32_t w = std::min(brick_[0], dims_[0] - x0), h = std::min(brick_[1], dims_[1] - y0);
      std::vector<uint8_t> voxels(size_t(w) * h * depth * vs_);
      for (uint32_t z = 0; z < depth; ++z)
        for (uint32_t y = 0; y < h; ++y)
          std::memcpy(&voxels[(size_t(z) * h + y) * w * vs_],
                      slab_.data() + size_t(z) * slice_bytes_ + (size_t(y0 + y) * dims_[0] + x0) * vs_, size_t(w) * vs_);
      Range r;
      dispatch(type_, [&](auto tag) { r = range_of<decltype(tag)>(voxels.data(), voxels.size() / vs_); });
      // All voxels equal the first exactly when the buffer equals itself shifted by one voxel.
      const bool uniform = std::memcmp(voxels.data(), voxels.data() + vs_, voxels.size() - vs_) == 0;
      Done& d = done[i];
      d.range = r;
      d.raw = voxels.size();
      d.entry.crc = scv::crc32(voxels.data(), voxels.size());
      d.entry.min = r.min();
      d.entry.max = r.max();
      if (!(uniform && !r.non_finite)) d.payload = compress(voxels.data(), voxels.size(), zstd_level_);
    });
    for (size_t i = 0; i < done.size(); ++i) {
      scv::BrickEntry& e = bricks_[size_t(bz) * nx * ny + i];
      e = done[i].entry;
      e.bytes = uint32_t(done[i].payload.size());
      e.offset = e.bytes ? out_.append(done[i].payload.data(), done[i].payload.size()) : 0;
      level_.raw_bytes += done[i].raw;
      range_.merge(done[i].range);  // the level's value range, from its bricks
      level_.compressed_bytes += e.bytes;
    }
  }

  // Level l + 1 voxel = mean of the 2x2x2 voxels of level l, indices clamped to the level.
  void feed_next(uint32_t z, const uint8_t* slice) {
    const bool last = z + 1 == dims_[2];
    if (z % 2 == 0) {
      pending_.assign(slice, slice + slice_bytes_);
      if (!last) return;
    }
    const uint8_t* a = pending_.data();
    const uint8_t* b = z % 2 == 0 ? pending_.data() : slice;
    const Dims nd = scv::next_level_dims(dims_);
    std::vector<uint8_t> child(static_cast<size_t>(nd[0]) * nd[1] * vs_);
    dispatch(type_, [&](auto tag) {
      using T = decltype(tag);
      tbb::parallel_for(uint32_t(0), nd[1], [&](uint32_t j) {
        const uint32_t y0 = 2 * j, y1 = std::min(2 * j + 1, dims_[1] - 1);
        for (uint32_t i = 0; i < nd[0]; ++i) {
          const uint32_t x0 = 2 * i, x1 = std::min(2 * i + 1, dims_[0] - 1);
          double sum = 0;
          for (const uint8_t* src : {a, b})
            for (uint32_t y : {y0, y1})
              for (uint32_t x : {x0, x1}) sum += load<T>(src + (size_t(y) * dims_[0] + x) * sizeof(T));
          store_voxel(type_, &child[(size_t(j) * nd[0] + i) * vs_], sum / 8.0);
        }
      });
    });
    next_->push_slice(child.data());
  }

  struct SliceRanges {
    uint32_t z;
    std::vector<Range> ranges;
  };
  uint32_t index_;
  Dims dims_;
  VoxelType type_;
  size_t vs_;
  Dims brick_;
  Output& out_;
  int zstd_level_;
  LevelBuilder* next_;
  scv::Level level_;
  BlockGrid grid_;
  std::vector<std::pair<uint32_t, uint32_t>> x_spans_;  // apron x range of each block column
  size_t slice_bytes_ = 0;
  std::vector<uint8_t> slab_, pending_;
  std::vector<scv::BrickEntry> bricks_;
  std::vector<scv::SummaryEntry> summaries_;
  std::deque<SliceRanges> window_;
  uint32_t next_z_ = 0, layers_done_ = 0;
  Range range_;
};

}  // namespace

ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options) {
  const VolumeInfo info = source.info();
  scv::Header header;
  header.type = info.type;
  header.dims = info.dims;
  header.brick = scv::brick_shape_for(info.type);
  header.level_count = scv::level_count_for(info.dims, header.brick);
  header.spacing = options.spacing ? *options.spacing : info.spacing;

  Output out(output);
  std::vector<std::unique_ptr<LevelBuilder>> levels(header.level_count);
  Dims d = info.dims;
  std::vector<Dims> level_dims;
  for (uint32_t l = 0; l < header.level_count; ++l, d = scv::next_level_dims(d)) level_dims.push_back(d);
  for (int l = int(header.level_count) - 1; l >= 0; --l)
    levels[l] = std::make_unique<LevelBuilder>(uint32_t(l), level_dims[l], info.type, out, options.zstd_level,
                                               l + 1 < int(header.level_count) ? levels[l + 1].get() : nullptr);

  const size_t slice_bytes = size_t(info.dims[0]) * info.dims[1] * voxel_size(info.type);
  const uint32_t batch = std::max<uint32_t>(1, uint32_t(std::min<size_t>(header.brick[2], (64u << 20) / slice_bytes)));
  std::vector<uint8_t> buffer(slice_bytes * batch);
  for (uint32_t z = 0; z < info.dims[2]; z += batch) {
    const uint32_t count = std::min(batch, info.dims[2] - z);
    source.read_slices(z, count, buffer.data());
    for (uint32_t i = 0; i < count; ++i) {
      levels[0]->push_slice(buffer.data() + size_t(i) * slice_bytes);
      if (options.progress) options.progress(z + i + 1, info.dims[2]);
    }
  }
  for (const auto& level : levels)
    if (!level->complete()) throw Error("internal error: pyramid level incomplete");

  for (auto& level : levels) level->write_indexes();
  const Range& range = levels[0]->value_range();
  header.value_min = std::isfinite(range.lo) ? range.lo : 0.0;
  header.value_max = std::isfinite(range.hi) ? range.hi : 0.0;

  std::time_t now = std::time(nullptr);
  char created[32];
  std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  const std::string metadata = nlohmann::json{{"source", source.description()},
                                              {"converter", "sparsecast 0.1.0"},
                                              {"created", created}}.dump();
  const uint64_t metadata_offset = out.append(metadata.data(), metadata.size());
  std::vector<uint8_t> dir(16 + scv::kLevelRecordBytes * header.level_count + 20, 0);
  std::memcpy(dir.data(), scv::kDirectoryMagic, 8);
  scv::put<uint32_t>(&dir[8], header.level_count);
  ConvertStats stats;
  for (uint32_t l = 0; l < header.level_count; ++l) {
    const scv::Level& lv = levels[l]->level();
    uint8_t* p = &dir[16 + scv::kLevelRecordBytes * l];
    for (int a = 0; a < 3; ++a) {
      scv::put<uint32_t>(p + 4 * a, lv.dims[a]);
      scv::put<uint32_t>(p + 12 + 4 * a, lv.bricks[a]);
      scv::put<uint32_t>(p + 24 + 4 * a, lv.blocks[a]);
    }
    scv::put<uint64_t>(p + 40, lv.brick_index_offset);
    scv::put<uint64_t>(p + 48, lv.summary_index_offset);
    scv::put<uint64_t>(p + 56, lv.raw_bytes);
    scv::put<uint64_t>(p + 64, lv.compressed_bytes);
    stats.bricks += levels[l]->bricks().size();
    for (const auto& b : levels[l]->bricks()) stats.empty_bricks += b.bytes == 0;
  }
  const size_t tail = 16 + scv::kLevelRecordBytes * header.level_count;
  scv::put<uint64_t>(&dir[tail], metadata_offset);
  scv::put<uint64_t>(&dir[tail + 8], metadata.size());
  scv::put<uint32_t>(&dir[tail + 16], scv::crc32(dir.data(), tail + 16));
  dir.resize(tail + 20);
  header.directory_offset = out.append(dir.data(), dir.size());
  stats.output_bytes = out.offset();

  uint8_t header_bytes[scv::kHeaderBytes];
  scv::encode_header(header, header_bytes);
  if (fseeko(out.file().handle(), 0, SEEK_SET) != 0) throw Error("cannot seek in '" + output + "'");
  out.file().write(header_bytes, sizeof header_bytes);
  out.file().commit();
  stats.input_bytes = info.byte_size();
  stats.levels = header.level_count;
  stats.value_min = header.value_min;
  stats.value_max = header.value_max;
  return stats;
}

}  // namespace sparsecast
