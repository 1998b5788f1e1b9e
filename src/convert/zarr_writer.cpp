#include "convert/zarr_writer.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>

#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"
#include "io/zarr_metadata.hpp"

// How the work is cut (formats/ome-zarr.md): one unit is one output file, a chunk (Zarr v2) or a
// shard (Zarr v3). A task assembles its unit's voxels from the bricks it overlaps (read_brick is a
// pread + zstd frame, safe from any thread), encodes the chunks and writes the file. The units of
// all levels form one parallel loop, so that small coarse levels do not leave cores idle at each
// level's end; tasks take the units in z-major order, the order the bricks lie in the .scv file.
// Memory is one unit's voxels plus its encoded bytes per thread (thread-local, reused: fresh pages
// cost more than compressing them on this VM, see convert_output.hpp).

namespace sparsecast {
namespace {

using nlohmann::json;

uint32_t ceil_div(uint32_t a, uint32_t b) { return a / b + (a % b != 0); }

struct LevelPlan {
  uint32_t level = 0;
  Dims dims{}, chunk{}, unit{}, units{}, inner{};  // x, y, z; unit = chunk (v2) or shard (v3)
  size_t unit_count() const { return size_t(units[0]) * units[1] * units[2]; }
};

struct Scratch {
  std::vector<uint8_t> region, chunk, encoded, file;
  std::vector<uint64_t> index;
  std::unique_ptr<ZSTD_CCtx, size_t (*)(ZSTD_CCtx*)> cctx{ZSTD_createCCtx(), ZSTD_freeCCtx};
};

// zstd through a context kept per thread (a fresh one per 64 KiB chunk costs as much as the
// compression); the frame is the one ZSTD_compress writes (content size, no checksum).
void encode(const zarr::Codec& codec, Scratch& s, const uint8_t* src, size_t n) {
  if (codec.kind != zarr::Compressor::Zstd) {
    s.encoded = zarr::encode_chunk(codec, src, n);
    return;
  }
  s.encoded.resize(ZSTD_compressBound(n));
  const size_t r = ZSTD_compressCCtx(s.cctx.get(), s.encoded.data(), s.encoded.size(), src, n, codec.level);
  if (ZSTD_isError(r)) throw Error(std::string("zstd: ") + ZSTD_getErrorName(r));
  s.encoded.resize(r);
}

bool all_zero(const uint8_t* p, size_t n) { return n == 0 || (p[0] == 0 && std::memcmp(p, p + 1, n - 1) == 0); }

void write_file(const std::string& path, const std::string& what, const uint8_t* data, size_t n) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) throw Error("writing " + what + " failed: " + std::strerror(errno) + " (partial output removed)");
  size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd, data + done, n - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) {
      const int saved = w < 0 ? errno : ENOSPC;
      ::close(fd);
      throw Error("writing " + what + " failed: " + std::strerror(saved) + " (partial output removed)");
    }
    done += size_t(w);
  }
  if (::close(fd) != 0) throw Error("writing " + what + " failed: " + std::strerror(errno) + " (partial output removed)");
}

void make_dir(const std::string& path, const std::string& output) {
  if (::mkdir(path.c_str(), 0777) != 0 && errno != EEXIST)
    throw Error("cannot write '" + output + "': " + std::strerror(errno));
}

json v3_codecs(const zarr::Codec& c) {
  json codecs = json::array({{{"name", "bytes"}, {"configuration", {{"endian", "little"}}}}});
  static const char* const shuffles[] = {"noshuffle", "shuffle", "bitshuffle"};
  switch (c.kind) {
    case zarr::Compressor::None: break;
    case zarr::Compressor::Blosc:
      codecs.push_back({{"name", "blosc"},
                        {"configuration", {{"cname", c.blosc_cname}, {"clevel", c.level},
                                           {"shuffle", shuffles[std::clamp(c.blosc_shuffle, 0, 2)]},
                                           {"typesize", c.typesize}, {"blocksize", c.blosc_blocksize}}}});
      break;
    case zarr::Compressor::Zstd:
      codecs.push_back({{"name", "zstd"}, {"configuration", {{"level", c.level}, {"checksum", false}}}});
      break;
    case zarr::Compressor::Gzip:
      codecs.push_back({{"name", "gzip"}, {"configuration", {{"level", c.level}}}});
      break;
    case zarr::Compressor::Zlib: throw Error("internal error: zlib in Zarr v3");
  }
  return codecs;
}

json zyx(const Dims& d) { return json::array({d[2], d[1], d[0]}); }
// The array shape, chunk or shard of a file of C channels: (z, y, x), or (c, z, y, x) with
// `channel` on the c axis (C, or 1 for a chunk: each holds one channel).
json czyx(uint32_t C, uint32_t channel, const Dims& d) {
  return C > 1 ? json::array({channel, d[2], d[1], d[0]}) : zyx(d);
}

// The multiscale of NGFF 0.4/0.5 (written by zarr::multiscales_attributes). Level l of the .scv has dims ceil(d_{l-1} / 2) and
// voxel i is the mean of level-0 voxels [i 2^l, (i + 1) 2^l) (formats/scv.md, clamped at the
// end), so its pitch is spacing 2^l. NGFF places voxel centres (the translation is where voxel 0's
// centre lies) and the .scv origin is the corner of voxel 0, which is also the corner of voxel 0
// of every level: scale = spacing 2^l, translation = origin + spacing 2^l / 2, the level-l voxel's
// half pitch past the corner. The reader (zarr_open) takes origin = translation - scale / 2, so a
// round trip keeps the origin. Exact for every voxel with a full 2^l footprint; where d_0 is not
// a multiple of 2^l the last voxel along that axis averages fewer voxels and its true centre lies
// up to half its pitch nearer the start: NGFF has one scale per axis and level, and spacing 2^l
// is the one that is exact for all the others. Once an axis is down to one voxel (d stops
// halving) that voxel covers the whole axis; the doubling scale is kept so that every level stays
// a 2x step, as NGFF tools expect. 2^l and 2^l / 2 are exact in double; each coordinate is one
// product and one sum, rounded once each.
zarr::Multiscale multiscale(const ScvReader& reader, const std::vector<LevelPlan>& plans, const std::string& name,
                            bool v05) {
  const scv::Header& h = reader.header();
  zarr::Multiscale m;
  m.version = v05 ? "0.5" : "0.4";
  m.name = name;
  // Several channels: the c axis first (NGFF orders axes time, channel, space), scale 1 and
  // translation 0 on it.
  const bool c = reader.channel_count() > 1;
  if (c) m.axes.push_back({"c", "channel", ""});
  for (const char* a : {"z", "y", "x"}) m.axes.push_back({a, "space", ""});
  for (const LevelPlan& p : plans) {
    const double f = std::ldexp(1.0, int(p.level)), shift = f / 2;
    m.paths.push_back(std::to_string(p.level));
    m.scale.push_back({h.spacing.z * f, h.spacing.y * f, h.spacing.x * f});
    m.translation.push_back(
        {h.origin.z + h.spacing.z * shift, h.origin.y + h.spacing.y * shift, h.origin.x + h.spacing.x * shift});
    if (c) m.scale.back().insert(m.scale.back().begin(), 1.0), m.translation.back().insert(m.translation.back().begin(), 0.0);
  }
  m.type = scv::pyramid_reduction_name(h.pyramid);
  m.metadata = {{"description", "2x2x2 " + m.type + " per level, sizes ceil(d / 2) (sparsecast .scv pyramid)"},
                {"method", "sparsecast export"}};
  return m;
}

class Writer {
 public:
  Writer(const ScvReader& reader, const ZarrExportOptions& o, std::string temp, std::string output)
      : reader_(reader), o_(o), temp_(std::move(temp)), output_(std::move(output)),
        vs_(voxel_size(reader.header().type)), channels_(reader.channel_count()) {
    const uint32_t count = o_.max_levels ? std::min<uint32_t>(o_.max_levels, uint32_t(reader.levels().size()))
                                         : uint32_t(reader.levels().size());
    for (uint32_t l = 0; l < count; ++l) {
      LevelPlan p;
      p.level = l;
      p.dims = reader.levels()[l].dims;
      p.chunk = o_.chunk;
      for (int a = 0; a < 3; ++a) {
        // A shard larger than the level (coarse levels) shrinks to the chunks the level needs:
        // still a multiple of the chunk, and no index full of empty entries.
        // In 64 bits: ceil(d / c) * c passes 2^32 for d near 2^32 (then clamped by the shard).
        p.unit[a] = v3() ? uint32_t(std::min<uint64_t>(o_.shard[a], uint64_t(ceil_div(p.dims[a], p.chunk[a])) * p.chunk[a]))
                         : p.chunk[a];
        p.units[a] = ceil_div(p.dims[a], p.unit[a]);
        p.inner[a] = p.unit[a] / p.chunk[a];
      }
      plans_.push_back(p);
      total_bytes_ += uint64_t(p.dims[0]) * p.dims[1] * p.dims[2] * vs_ * channels_;
    }
    my_bytes_ = total_bytes_;
  }

  // Under mpirun (util/mpi.hpp) rank `rank` of `ranks` writes a contiguous run of the units,
  // about 1/ranks of the voxels; rank 0 writes the metadata and makes the directories first.
  ZarrExportStats run(int rank = 0, int ranks = 1) {
    if (rank == 0) write_metadata();
    // First global unit number of each level; a level's units channel after channel.
    std::vector<size_t> first{0};
    for (const LevelPlan& p : plans_) {
      if (rank == 0)
        for (uint32_t c = 0; c < channels_; ++c) make_directories(p, c);
      first.push_back(first.back() + p.unit_count() * channels_);
    }
    size_t begin = 0, end = first.back();
    if (ranks > 1) {
      mpi::barrier();  // the directories exist before any rank writes into them
      // Unit u goes to rank floor(bytes before u * ranks / all bytes): nondecreasing in u, so each
      // rank's units are one run, and each run about total / ranks bytes (within a unit).
      uint64_t before = 0;
      my_bytes_ = 0;
      begin = end = 0;
      for (size_t l = 0; l < plans_.size(); ++l) {
        const LevelPlan& p = plans_[l];
        for (size_t i = 0; i < p.unit_count() * channels_; ++i) {
          const size_t k = i % p.unit_count();
          const uint64_t ix = k % p.units[0], iy = k / p.units[0] % p.units[1], iz = k / (size_t(p.units[0]) * p.units[1]);
          uint64_t bytes = vs_;
          const uint64_t at[3] = {ix, iy, iz};
          for (int a = 0; a < 3; ++a) bytes *= std::min<uint64_t>(p.unit[a], p.dims[a] - at[a] * p.unit[a]);
          // (In doubles: nondecreasing in `before`, which is all the split needs.)
          const int owner = std::min(ranks - 1, int(double(before) / double(total_bytes_) * ranks));
          const size_t u = first[l] + i;
          if (owner < rank) begin = end = u + 1;
          if (owner == rank) end = u + 1, my_bytes_ += bytes;
          before += bytes;
        }
      }
    }
    tbb::parallel_for(
        tbb::blocked_range<size_t>(begin, end, 1),
        [&](const tbb::blocked_range<size_t>& r) {
          for (size_t u = r.begin(); u != r.end(); ++u) {
            const size_t l = size_t(std::upper_bound(first.begin(), first.end(), u) - first.begin()) - 1;
            const size_t n = plans_[l].unit_count();
            process_unit(plans_[l], (u - first[l]) % n, uint32_t((u - first[l]) / n));
          }
        },
        tbb::simple_partitioner());
    ZarrExportStats s;
    s.levels = uint32_t(plans_.size());
    s.chunks = chunks_;
    s.empty_chunks = empty_;
    s.files = files_;
    s.input_bytes = total_bytes_;
    s.output_bytes = out_bytes_;
    return s;
  }

 private:
  bool v3() const { return o_.zarr_version == 3; }
  // The directory of a level's chunk keys of one channel: "l", "l/c" (v3), then "/channel" for
  // several channels (the c axis is the first of the key).
  std::string level_dir(const LevelPlan& p, uint32_t channel) const {
    return temp_ + "/" + std::to_string(p.level) + (v3() ? "/c" : "") +
           (channels_ > 1 ? "/" + std::to_string(channel) : "");
  }

  void put(const std::string& rel, std::string text) {
    text += '\n';
    write_file(temp_ + "/" + rel, "'" + output_ + "/" + rel + "'", reinterpret_cast<const uint8_t*>(text.data()),
               text.size());
    out_bytes_ += text.size();
  }

  void write_metadata() {
    const std::string type = v3() ? zarr::v3_data_type(sample_type_of(reader_.header().type))
                                  : zarr::v2_dtype(sample_type_of(reader_.header().type));
    json attributes = zarr::multiscales_attributes(multiscale(reader_, plans_, o_.name, v3()));
    if (channels_ > 1) {
      std::vector<std::pair<double, double>> ranges;
      for (uint32_t c = 0; c < channels_; ++c) ranges.push_back(reader_.channel_range(c));
      (v3() ? attributes["ome"]["omero"] : attributes["omero"]) = zarr::omero_attributes(reader_.channels(), ranges);
    }
    if (v3()) {
      put("zarr.json", json{{"zarr_format", 3}, {"node_type", "group"}, {"attributes", attributes}}.dump(2));
    } else {
      put(".zgroup", json{{"zarr_format", 2}}.dump(2));
      put(".zattrs", attributes.dump(2));
    }
    for (const LevelPlan& p : plans_) {
      const std::string l = std::to_string(p.level);
      make_dir(temp_ + "/" + l, output_);
      if (v3()) {
        const json sharding = {{"name", "sharding_indexed"},
                               {"configuration",
                                {{"chunk_shape", czyx(channels_, 1, p.chunk)}, {"codecs", v3_codecs(o_.codec)},
                                 {"index_codecs", json::array({{{"name", "bytes"}, {"configuration", {{"endian", "little"}}}},
                                                               {{"name", "crc32c"}}})},
                                 {"index_location", "end"}}}};
        put(l + "/zarr.json",
            json{{"zarr_format", 3}, {"node_type", "array"}, {"shape", czyx(channels_, channels_, p.dims)},
                 {"data_type", type},
                 {"chunk_grid", {{"name", "regular"}, {"configuration", {{"chunk_shape", czyx(channels_, 1, p.unit)}}}}},
                 {"chunk_key_encoding", {{"name", "default"}, {"configuration", {{"separator", "/"}}}}},
                 {"fill_value", 0}, {"codecs", json::array({sharding})}, {"attributes", json::object()},
                 {"dimension_names", channels_ > 1 ? json{"c", "z", "y", "x"} : json{"z", "y", "x"}}}
                .dump(2));
      } else {
        put(l + "/.zarray",
            json{{"zarr_format", 2}, {"shape", czyx(channels_, channels_, p.dims)}, {"chunks", czyx(channels_, 1, p.chunk)},
                 {"dtype", type},
                 {"compressor", zarr::v2_compressor_json(o_.codec)}, {"fill_value", 0}, {"order", "C"}, {"filters", nullptr},
                 {"dimension_separator", "/"}}
                .dump(2));
      }
    }
  }

  // Directories of every chunk (shard) row, made before the tasks start (so that tasks only
  // create files). Rows whose chunks are all empty keep an empty directory: harmless in Zarr.
  void make_directories(const LevelPlan& p, uint32_t channel) {
    const std::string base = level_dir(p, channel);
    if (channels_ > 1) make_dir(base.substr(0, base.rfind('/')), output_);  // "l/c" of v3 (made once is enough)
    make_dir(base, output_);
    for (uint32_t z = 0; z < p.units[2]; ++z) {
      const std::string dz = base + "/" + std::to_string(z);
      make_dir(dz, output_);
      for (uint32_t y = 0; y < p.units[1]; ++y) make_dir(dz + "/" + std::to_string(y), output_);
    }
  }

  // Copies the level's voxels in [lo, hi) (x, y, z) into `region` (full `shape`, zeros outside
  // the level). False when every brick it touches is empty with value 0 (nothing read).
  bool assemble(const LevelPlan& p, const Dims& lo, const Dims& hi, const Dims& shape, std::vector<uint8_t>& region,
                uint32_t channel) {
    const scv::Level& lv = reader_.levels()[p.level];
    const Dims& S = reader_.header().brick;
    const auto& entries = reader_.bricks(p.level, channel);
    const size_t ux = shape[0], uy = shape[1];
    if (shape == S && hi[0] - lo[0] == S[0] && hi[1] - lo[1] == S[1] && hi[2] - lo[2] == S[2]) {
      // The fast path: the unit is one whole brick, whose bytes (x fastest) are the chunk's C
      // order: no zeroing, no copy.
      const uint32_t bx = lo[0] / S[0], by = lo[1] / S[1], bz = lo[2] / S[2];
      const scv::BrickEntry& e = entries[(size_t(bz) * lv.bricks[1] + by) * lv.bricks[0] + bx];
      if (e.bytes == 0 && e.min == 0 && !std::signbit(e.min)) return false;
      region = reader_.read_brick(p.level, bx, by, bz, channel);
      return true;
    }
    region.assign(size_t(shape[0]) * shape[1] * shape[2] * vs_, 0);
    bool any = false;
    for (uint32_t bz = lo[2] / S[2]; bz <= (hi[2] - 1) / S[2]; ++bz)
      for (uint32_t by = lo[1] / S[1]; by <= (hi[1] - 1) / S[1]; ++by)
        for (uint32_t bx = lo[0] / S[0]; bx <= (hi[0] - 1) / S[0]; ++bx) {
          const scv::BrickEntry& e = entries[(size_t(bz) * lv.bricks[1] + by) * lv.bricks[0] + bx];
          // An empty brick is one value (formats/scv.md); +0 is all-zero bytes in every voxel
          // type (-0.0f is not, and is written).
          if (e.bytes == 0 && e.min == 0 && !std::signbit(e.min)) continue;
          any = true;
          const std::vector<uint8_t> brick = reader_.read_brick(p.level, bx, by, bz, channel);
          const Dims b0{bx * S[0], by * S[1], bz * S[2]};
          const size_t w = std::min(S[0], p.dims[0] - b0[0]), h = std::min(S[1], p.dims[1] - b0[1]);
          Dims a{}, c{};  // intersection [a, c) of the brick and the unit, level coordinates
          for (int k = 0; k < 3; ++k) {
            a[k] = std::max(lo[k], b0[k]);
            c[k] = std::min(hi[k], std::min(b0[k] + S[k], p.dims[k]));
          }
          const size_t row = size_t(c[0] - a[0]) * vs_;
          for (uint32_t z = a[2]; z < c[2]; ++z)
            for (uint32_t y = a[1]; y < c[1]; ++y)
              std::memcpy(&region[(((z - lo[2]) * uy + (y - lo[1])) * ux + (a[0] - lo[0])) * vs_],
                          &brick[(((z - b0[2]) * h + (y - b0[1])) * w + (a[0] - b0[0])) * vs_], row);
        }
    return any;
  }

  void process_unit(const LevelPlan& p, size_t u, uint32_t channel) {
    Scratch& s = scratch_.local();
    const uint32_t ix = uint32_t(u % p.units[0]), iy = uint32_t(u / p.units[0] % p.units[1]),
                   iz = uint32_t(u / (size_t(p.units[0]) * p.units[1]));
    const Dims lo{ix * p.unit[0], iy * p.unit[1], iz * p.unit[2]};
    Dims hi{};
    for (int a = 0; a < 3; ++a) hi[a] = uint32_t(std::min<uint64_t>(uint64_t(lo[a]) + p.unit[a], p.dims[a]));
    // v3 with one-brick chunks assembles each inner chunk alone (no shard-sized copy: each is a
    // brick, taken as it is); other chunk shapes assemble the shard once, so that no brick is
    // read twice.
    const bool per_chunk = v3() && p.chunk == reader_.header().brick;
    const bool any = per_chunk || assemble(p, lo, hi, p.unit, s.region, channel);
    const std::string key = (channels_ > 1 ? std::to_string(channel) + "/" : "") + std::to_string(iz) + "/" +
                            std::to_string(iy) + "/" + std::to_string(ix);
    const std::string path = level_dir(p, channel) + "/" + std::to_string(iz) + "/" + std::to_string(iy) + "/" +
                             std::to_string(ix);
    const std::string what = (v3() ? "shard " : "chunk ") + key + " of level " + std::to_string(p.level) + " of '" +
                             output_ + "'";
    const size_t chunk_bytes = size_t(p.chunk[0]) * p.chunk[1] * p.chunk[2] * vs_;
    uint64_t written = 0, empty = 0, chunks = 0;
    if (!v3()) {
      chunks = 1;
      if (!any || all_zero(s.region.data(), chunk_bytes)) {
        empty = 1;
      } else {
        encode(o_.codec, s, s.region.data(), chunk_bytes);
        write_file(path, what, s.encoded.data(), s.encoded.size());
        written = s.encoded.size();
      }
    } else {
      // Shard: the encoded inner chunks, then the index of (offset, nbytes) u64 pairs per inner
      // chunk in C order (x fastest), then CRC-32C of the index (sharding_indexed, index at the
      // end). Empty chunks have 2^64 - 1 in both fields. Inner chunks past the level's end (an
      // edge shard) are empty as well.
      const size_t n = size_t(p.inner[0]) * p.inner[1] * p.inner[2];
      s.index.assign(2 * n, ~uint64_t(0));
      s.file.clear();
      s.chunk.resize(chunk_bytes);
      const size_t ux = p.unit[0], uy = p.unit[1], row = size_t(p.chunk[0]) * vs_;
      for (size_t i = 0; i < n; ++i) {
        const uint32_t cx = uint32_t(i % p.inner[0]), cy = uint32_t(i / p.inner[0] % p.inner[1]),
                       cz = uint32_t(i / (size_t(p.inner[0]) * p.inner[1]));
        // (64-bit: a chunk past the end of a level near 2^32 voxels must not wrap.)
        if (uint64_t(lo[0]) + uint64_t(cx) * p.chunk[0] >= p.dims[0] ||
            uint64_t(lo[1]) + uint64_t(cy) * p.chunk[1] >= p.dims[1] ||
            uint64_t(lo[2]) + uint64_t(cz) * p.chunk[2] >= p.dims[2])
          continue;  // outside the array: not counted as a chunk
        ++chunks;
        if (!any) { ++empty; continue; }
        if (per_chunk) {
          const Dims clo{lo[0] + cx * p.chunk[0], lo[1] + cy * p.chunk[1], lo[2] + cz * p.chunk[2]};
          Dims chi{};
          for (int a = 0; a < 3; ++a) chi[a] = uint32_t(std::min<uint64_t>(uint64_t(clo[a]) + p.chunk[a], p.dims[a]));
          if (!assemble(p, clo, chi, p.chunk, s.chunk, channel)) { ++empty; continue; }
        } else {
          for (uint32_t z = 0; z < p.chunk[2]; ++z)
            for (uint32_t y = 0; y < p.chunk[1]; ++y)
              std::memcpy(&s.chunk[(size_t(z) * p.chunk[1] + y) * row],
                          &s.region[(((cz * p.chunk[2] + z) * uy + cy * p.chunk[1] + y) * ux + cx * p.chunk[0]) * vs_],
                          row);
        }
        if (all_zero(s.chunk.data(), chunk_bytes)) { ++empty; continue; }
        encode(o_.codec, s, s.chunk.data(), chunk_bytes);
        s.index[2 * i] = s.file.size();
        s.index[2 * i + 1] = s.encoded.size();
        s.file.insert(s.file.end(), s.encoded.begin(), s.encoded.end());
      }
      if (empty < chunks) {  // an all-empty shard is no file (missing = fill value)
        const size_t at = s.file.size();
        s.file.resize(at + 16 * n + 4);
        std::memcpy(&s.file[at], s.index.data(), 16 * n);  // little-endian host (scv_format.cpp)
        const uint32_t crc = zarr::crc32c(&s.file[at], 16 * n);
        std::memcpy(&s.file[at + 16 * n], &crc, 4);
        write_file(path, what, s.file.data(), s.file.size());
        written = s.file.size();
      }
    }
    chunks_ += chunks;
    empty_ += empty;
    files_ += written > 0;
    out_bytes_ += written;
    const uint64_t done = done_bytes_ += uint64_t(hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]) * vs_;
    if (o_.progress) {
      const std::lock_guard<std::mutex> lock(progress_mutex_);
      o_.progress(done, my_bytes_);  // under mpirun: this rank's share
    }
  }

  const ScvReader& reader_;
  const ZarrExportOptions& o_;
  const std::string temp_, output_;
  const size_t vs_;
  const uint32_t channels_;  // C > 1: a c axis first, chunks of one channel
  std::vector<LevelPlan> plans_;
  uint64_t total_bytes_ = 0, my_bytes_ = 0;
  std::atomic<uint64_t> chunks_{0}, empty_{0}, files_{0}, out_bytes_{0}, done_bytes_{0};
  std::mutex progress_mutex_;
  tbb::enumerable_thread_specific<Scratch> scratch_;
};

}  // namespace

ZarrExportStats export_ome_zarr(const ScvReader& reader, const std::string& output, const ZarrExportOptions& options) {
  const ZarrExportOptions o = resolve_zarr_options(reader, options);
  std::string name = output;
  while (name.size() > 1 && name.back() == '/') name.pop_back();
  if (!mpi::distributed()) {
    AtomicDirectory dir(output, o.replace_output);
    Writer writer(reader, o, dir.temp_path(), name);
    const ZarrExportStats stats = writer.run();
    dir.commit();
    return stats;
  }
  // Under mpirun: rank 0's temporary directory (its name to all, removed by any rank that a
  // signal stops), every rank's chunks or shards in it, rank 0's rename once all are written.
  const int R = mpi::rank();
  std::unique_ptr<AtomicDirectory> dir;
  std::string temp;
  if (R == 0) dir = std::make_unique<AtomicDirectory>(output, o.replace_output), temp = dir->temp_path();
  temp = mpi::broadcast(temp, 0);
  std::optional<SignalCleanup> guard;
  if (R != 0) guard.emplace(temp, true);
  Writer writer(reader, o, temp, name);
  ZarrExportStats stats = writer.run(R, mpi::size());
  std::vector<uint8_t> mine(4 * sizeof(uint64_t));
  const uint64_t counts[4] = {stats.chunks, stats.empty_chunks, stats.files, stats.output_bytes};
  std::memcpy(mine.data(), counts, sizeof counts);
  stats.chunks = stats.empty_chunks = stats.files = stats.output_bytes = 0;
  for (const std::vector<uint8_t>& b : mpi::allgather(mine)) {  // also: every rank has written
    uint64_t c[4];
    std::memcpy(c, b.data(), sizeof c);
    stats.chunks += c[0], stats.empty_chunks += c[1], stats.files += c[2], stats.output_bytes += c[3];
  }
  if (R == 0) dir->commit();
  return stats;
}

}  // namespace sparsecast
