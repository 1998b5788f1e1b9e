// The in-place index of a Zarr store (zarr_index.hpp): its place, its build through convert's
// LevelBuilder (external levels: ranges, CRCs, summaries, no payload), its staleness check.
#include "convert/zarr_index.hpp"

#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include <tbb/task_arena.h>

#include "convert/level_builder.hpp"
#include "convert/scv_assembly.hpp"
#include "core/checked.hpp"
#include "io/chunk_store.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "io/zarr_array.hpp"
#include "io/zarr_bricks.hpp"
#include "util/error.hpp"
#include "util/progress.hpp"

namespace sparsecast {
namespace {

namespace fs = std::filesystem;
using convert_detail::ChannelLevels;
using convert_detail::LevelBuilder;

constexpr const char* kBesideName = ".sparsecast-index.scv";

bool is_metadata_name(const std::string& n) {
  return n == ".zarray" || n == ".zattrs" || n == ".zgroup" || n == "zarr.json";
}

uint64_t fnv1a(const std::string& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

std::string cache_dir() {
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x == '/') return std::string(x) + "/sparsecast";
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.cache/sparsecast";
  throw Error("no cache directory for the in-place index: set XDG_CACHE_HOME or HOME");
}

// The store's level k as a source (k > 0 only for a group given as such).
std::unique_ptr<SlabSource> level_source(std::shared_ptr<zarr::ChunkStore> store, const std::string& location,
                                         bool group, uint32_t k) {
  RawReadOptions o;
  if (group) o.level = k;
  return open_zarr_source(std::move(store), location, o);
}

}  // namespace

std::string dataset_location(const std::string& data) {
  std::string d = data;
  if (zarr::is_url(d)) {
    while (d.size() > 1 && d.back() == '/') d.pop_back();
    const size_t slash = d.rfind('/');
    if (slash != std::string::npos && is_metadata_name(d.substr(slash + 1))) d = d.substr(0, slash);
    return d;
  }
  fs::path p = fs::absolute(data).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  if (is_metadata_name(p.filename().string())) p = p.parent_path();
  return p.string();
}

std::string cache_index_path(const std::string& location) {
  char name[32];
  std::snprintf(name, sizeof name, "%016" PRIx64 ".scv", fnv1a(location));
  return cache_dir() + "/" + name;
}

std::string index_path_for(const std::string& data, bool cache) {
  const std::string location = dataset_location(data);
  if (!cache && !zarr::is_url(location) && ::access(location.c_str(), W_OK) == 0) return location + "/" + kBesideName;
  return cache_index_path(location);
}

IndexBuild build_zarr_index(const std::string& data, const std::string& output, bool show_progress) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string location = dataset_location(data);
  std::shared_ptr<zarr::ChunkStore> store = zarr::open_store(location);
  const zarr::OpenedArray a0 = zarr::open_array(store, location, {});
  const std::string what = "'" + data + "'";
  if (a0.channels.size() > 1)
    throw Error(what + " has " + std::to_string(a0.channels.size()) + " channels; streaming in place reads one: "
                "convert it (sparsecast convert " + data + " -o " + fs::path(location).stem().string() + ".scv)");
  const Dims brick = scv::brick_shape_for(a0.info.type);
  if (const std::string why = zarr::brick_alignment_problem(a0, brick); !why.empty())
    throw Error(what + " cannot be streamed in place: " + why + "; convert it (sparsecast convert " + data +
                " -o OUT.scv) or read it whole (--residency dense)");
  const bool group = !a0.group.empty() && dataset_location(a0.group) == location;
  std::unique_ptr<SlabSource> src0 = level_source(store, location, group, 0);
  scv::Header header = convert_detail::plan_header(*src0, {}, 1);
  header.external = true;
  const uint32_t L = header.level_count;
  std::vector<Dims> dims{header.dims};
  for (uint32_t l = 1; l < L; ++l) dims.push_back(scv::next_level_dims(dims.back()));

  // The store's levels used in place: while each halves the one before and holds whole bricks.
  std::vector<zarr::OpenedArray> arrays{a0};
  std::vector<std::unique_ptr<SlabSource>> sources;
  sources.push_back(std::move(src0));
  for (uint32_t k = 1; group && k < std::min<uint64_t>(a0.levels, L); ++k) {
    RawReadOptions o;
    o.level = k;
    zarr::OpenedArray a = zarr::open_array(store, location, o);
    std::string why;
    if (a.info.dims != dims[k])
      why = "is " + format_dims(a.info.dims) + ", not " + format_dims(dims[k]) + " (level " + std::to_string(k - 1) +
            " halved, rounded up)";
    else if (a.info.type != header.type)
      why = "has another voxel type";
    else
      why = zarr::brick_alignment_problem(a, brick);
    if (!why.empty()) {
      std::fprintf(stderr, "note: level %u of %s %s: levels %u and below are computed into the index\n", k,
                   data.c_str(), why.c_str(), k);
      break;
    }
    arrays.push_back(std::move(a));
    sources.push_back(level_source(store, location, group, k));
  }
  const uint32_t K = uint32_t(arrays.size());

  std::vector<std::unique_ptr<LevelBuilder>> levels(L);
  convert_detail::Output out(output, true);  // appended to from both threads (below)
  // Level 0 and the coarser levels have a workspace each (its per-thread scratch is not shared).
  convert_detail::Workspace ws, ws_coarse;
  ws.level0_slabs = ws_coarse.level0_slabs = checked::ceil_div(header.dims[2], header.brick[2]);
  // Stored levels K.. below the last external one, which feeds them; external levels alone.
  for (int l = int(L) - 1; l >= 0; --l) {
    LevelBuilder* next = (uint32_t(l) + 1 >= K && uint32_t(l) + 1 < L) ? levels[l + 1].get() : nullptr;
    levels[l] = std::make_unique<LevelBuilder>(dims[l], header.type, out, l == 0 ? ws : ws_coarse, next, uint32_t(l));
    if (uint32_t(l) < K) levels[l]->set_external(true);
  }
  uint64_t total = 0, data_bytes = 0;
  for (uint32_t k = 0; k < K; ++k) total += dims[k][2], data_bytes += sources[k]->info().byte_size();
  std::optional<ProgressLine> progress;
  if (show_progress) progress.emplace("index", double(data_bytes), ProgressLine::Options{.tenths = false, .delay_s = 1.0});
  std::vector<std::vector<uint64_t>> sizes(K);
  std::vector<uint64_t> slices_done(K, 0);  // per level, under progress_mutex
  std::mutex progress_mutex;
  const auto index_level = [&](uint32_t k) {
    sizes[k] = zarr::local_chunk_sizes(arrays[k]);
    convert_detail::feed_level0(*sources[k], *levels[k], 0, dims[k][2], [&](uint32_t z) {
      std::lock_guard<std::mutex> lock(progress_mutex);
      slices_done[k] = z;
      uint64_t done = 0;
      for (const uint64_t n : slices_done) done += n;
      if (progress) progress->update(done, total);
    }, nullptr);
    if (zarr::local_chunk_sizes(arrays[k]) != sizes[k])
      throw Error("'" + arrays[k].meta.dir + "' changed while it was indexed: index it again");
    sources[k].reset();
  };
  // The coarser external levels (an eighth of level 0's voxels and fewer, their reads mostly
  // round trips over HTTP: 0.45 s of the heart's 1.9 s at 50 ms, docs/benchmarks.md) are read
  // on a second thread, in a task arena of their own, while level 0 is: the two share the pool
  // of requests and the cores, and the file's writer (Output appends under its lock).
  std::exception_ptr coarse_error;
  std::thread coarse;
  if (K > 1)
    coarse = std::thread([&] {
      try {
        tbb::task_arena arena;
        arena.execute([&] {
          for (uint32_t k = 1; k < K; ++k) index_level(k);
        });
      } catch (...) {
        coarse_error = std::current_exception();
      }
    });
  try {
    index_level(0);
  } catch (...) {
    if (coarse.joinable()) coarse.join();
    throw;
  }
  if (coarse.joinable()) coarse.join();
  if (coarse_error) std::rethrow_exception(coarse_error);
  for (const auto& level : levels)
    if (!level->complete()) throw Error("internal error: index level incomplete");
  out.finish();
  if (progress) progress->finish();

  ChannelLevels ch;
  scv::External external{location, {}};
  for (uint32_t l = 0; l < L; ++l) {
    ch.levels.push_back(levels[l]->level());
    ch.bricks.push_back(levels[l]->bricks());
    ch.summaries.push_back(levels[l]->summaries());
  }
  ch.range = levels[0]->value_range();
  for (uint32_t k = 0; k < K; ++k) {
    scv::Level& lv = ch.levels[k];
    lv.flags = scv::kLevelExternal;
    // Each non-empty brick's entry records its chunk's stored size (local stores), checked when
    // the chunk is read; a remote store's sizes are left unrecorded (the CRC of the voxels stays).
    if (!sizes[k].empty())
      for (size_t i = 0; i < ch.bricks[k].size(); ++i) {
        scv::BrickEntry& e = ch.bricks[k][i];
        if (e.bytes != scv::kExternalSizeUnknown) continue;
        const uint64_t bx = i % lv.bricks[0], by = i / lv.bricks[0] % lv.bricks[1],
                       bz = i / (uint64_t(lv.bricks[0]) * lv.bricks[1]);
        const uint64_t s = sizes[k][zarr::chunk_number(arrays[k], bx * brick[0], by * brick[1], bz * brick[2])];
        if (s > 0 && s < scv::kExternalSizeUnknown) e.bytes = uint32_t(s);
      }
    external.levels.push_back({k, arrays[k].meta.dir, zarr::metadata_crc(arrays[k]), zarr::chunk_sizes_crc(sizes[k])});
  }
  levels.clear();
  ConvertStats stats;
  nlohmann::json source_metadata = arrays[0].metadata;
  std::vector<uint8_t> tail = convert_detail::encode_tail(header, {ch}, out.offset(), "in-place index of " + location,
                                                          source_metadata, {}, stats, scv::encode_external(external));
  out.append(tail.data(), tail.size());
  const uint64_t bytes = out.offset();
  out.finish();
  uint8_t head[scv::kHeaderBytes];
  scv::encode_header(header, head);
  if (fseeko(out.file().handle(), 0, SEEK_SET) != 0) throw Error("writing '" + output + "' failed");
  out.file().write(head, sizeof head);
  out.file().commit();
  IndexBuild b;
  b.path = output;
  b.levels = L;
  b.external_levels = K;
  b.index_bytes = bytes;
  b.data_bytes = data_bytes;
  b.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return b;
}

namespace {

// "" when the index at `path` is usable for `location`, else why not.
std::string index_problem(const std::string& path, const std::string& location) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return "absent";
  try {
    const ScvReader r(path);
    if (!r.is_in_place()) return "not an in-place index";
    if (r.external_location() != location) return "stale: it indexes '" + r.external_location() + "'";
    return "";
  } catch (const StaleIndex& e) {
    return e.what();  // "... is stale: why"
  } catch (const Error& e) {
    return std::string("unreadable: ") + e.what();
  }
}

}  // namespace

std::string ensure_zarr_index(const std::string& data, const std::function<void()>& beside) {
  const std::string location = dataset_location(data);
  const std::string path = index_path_for(data);
  const std::string problem = index_problem(path, location);
  if (problem.empty()) return path;
  if (path.rfind(cache_dir(), 0) == 0) {
    std::error_code ec;
    fs::create_directories(cache_dir(), ec);
    if (ec) throw Error("cannot create the index cache directory '" + cache_dir() + "': " + ec.message());
  }
  // One line, after the build (its progress line shows while it runs), so that a refusal stays
  // the only line of a failure.
  std::thread beside_thread;
  if (beside)
    beside_thread = std::thread([&beside] {
      try {
        beside();
      } catch (...) {
      }
    });
  IndexBuild b;
  try {
    b = build_zarr_index(data, path, true);
  } catch (...) {
    if (beside_thread.joinable()) beside_thread.join();
    throw;
  }
  if (beside_thread.joinable()) beside_thread.join();
  // The build's buffers (a chunk row, slabs, stored chunks) are freed; hand their pages back
  // before the render that follows allocates its own (peak RSS of a URL with no index).
  malloc_trim(0);
  std::fprintf(stderr, "index: built %s (%.1f KiB, %.2f s; the index there was %s)\n", b.path.c_str(),
               b.index_bytes / 1024.0, b.seconds, problem.c_str());
  return path;
}

std::pair<std::string, std::string> zarr_index_state(const std::string& data) {
  const std::string path = index_path_for(data);
  const std::string problem = index_problem(path, dataset_location(data));
  return {path, problem.empty() ? "fresh" : problem};
}

}  // namespace sparsecast
