// sparsecast.convert and sparsecast.export: app's typed jobs (app/convert_jobs.hpp) on a worker
// thread while the calling thread, holding the GIL only between waits, calls the progress callback
// and checks for signals. Ctrl-C (KeyboardInterrupt) or an exception raised by the callback makes
// the job's next progress call throw, which unwinds it through its AtomicFile / AtomicDirectory:
// the temporary is removed and no output is left (util/atomic_file.hpp).
#include <pybind11/stl.h>

#include <condition_variable>
#include <exception>
#include <mutex>
#include <optional>
#include <thread>

#include "app/convert_jobs.hpp"
#include "py_common.hpp"
#include "util/error.hpp"

namespace sparsecast::py {
namespace {

struct Cancelled {};  // thrown on the job's thread once Python asked it to stop

// Runs a job on a worker thread while the calling (Python) thread serves its progress calls.
// Each progress call waits until Python has seen it (the callback called, signals checked), so
// that an exception raised there stops the job at that call, even at its last one; between calls
// the Python thread checks for signals every 50 ms, and the next call stops the job.
class Supervisor {
 public:
  void progress(uint64_t done, uint64_t total) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (cancel_) throw Cancelled{};
    done_ = done, total_ = total;
    const uint64_t ticket = ++posted_;
    cv_.notify_all();
    cv_.wait(lock, [&] { return cancel_ || served_ >= ticket; });
    if (cancel_) throw Cancelled{};
  }

  void run(const std::function<void()>& job, const pyb::object& callback) {
    std::exception_ptr failure;
    bool finished = false;
    std::thread worker([&] {
      try {
        job();
      } catch (const Cancelled&) {
      } catch (...) {
        failure = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(mutex_);
      finished = true;
      cv_.notify_all();
    });
    std::optional<pyb::error_already_set> raised;
    for (;;) {
      bool over = false;
      uint64_t ticket = 0, done = 0, total = 0;
      {
        pyb::gil_scoped_release release;
        std::unique_lock<std::mutex> lock(mutex_);
        // 50 ms: how soon Ctrl-C is noticed while the job reports no progress.
        cv_.wait_for(lock, std::chrono::milliseconds(50), [&] { return finished || posted_ > served_; });
        over = finished, ticket = posted_, done = done_, total = total_;
      }
      if (!raised) {
        try {
          if (ticket > seen_ && !callback.is_none()) callback(done, total);
          if (PyErr_CheckSignals() != 0) throw pyb::error_already_set();
        } catch (pyb::error_already_set& e) {
          raised = std::move(e);
        }
      }
      seen_ = ticket;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (raised) cancel_ = true;
        served_ = ticket;
        cv_.notify_all();
      }
      if (over) break;
    }
    {
      pyb::gil_scoped_release release;
      worker.join();
    }
    if (raised) throw *raised;  // the job stopped (or had finished): Python's exception, as raised
    if (failure) std::rethrow_exception(failure);
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  bool cancel_ = false;
  uint64_t posted_ = 0, served_ = 0, seen_ = 0;  // progress calls made, answered, passed to Python
  uint64_t done_ = 0, total_ = 0;
};

Dims xyz_of(const pyb::object& zyx, const char* name) {
  const auto v = zyx.cast<std::vector<long long>>();
  if (v.size() != 3) throw Error(std::string(name) + " must be (z, y, x)");
  for (long long d : v)
    if (d < 1 || d > (1ll << 31)) throw Error(std::string(name) + " must be positive integers");
  return {uint32_t(v[2]), uint32_t(v[1]), uint32_t(v[0])};
}

pyb::dict convert(pyb::object src, const std::string& dst, pyb::object progress, bool force, pyb::object dims,
                  pyb::object dtype, pyb::object spacing, std::optional<uint32_t> channel,
                  std::optional<uint32_t> timepoint, std::optional<uint32_t> level, const std::string& pyramid,
                  int zstd_level, bool allow_truncated) {
  app::ConvertJob job;
  const pyb::object fspath = pyb::module_::import("os").attr("fspath");
  if (pyb::isinstance<pyb::str>(src) || pyb::hasattr(src, "__fspath__")) {
    job.inputs.push_back(fspath(src).cast<std::string>());
  } else {
    for (pyb::handle s : src) job.inputs.push_back(fspath(s).cast<std::string>());
  }
  job.output = dst;
  if (!dims.is_none()) job.raw.dims = xyz_of(dims, "dims");
  if (!dtype.is_none()) job.raw.type = voxel_type_of(pyb::dtype::from_args(dtype), "convert()");
  if (!spacing.is_none()) {
    const auto s = spacing.cast<std::vector<double>>();
    if (s.size() != 3) throw Error("spacing must be (z, y, x)");
    job.spacing = Vec3{s[2], s[1], s[0]};
  }
  job.raw.channel = channel, job.raw.timepoint = timepoint, job.raw.level = level;
  job.raw.allow_truncated = allow_truncated;
  job.force = force;
  job.zstd_level = zstd_level;
  job.pyramid = scv::parse_pyramid_reduction(pyramid);
  Supervisor supervisor;
  job.progress = [&](uint32_t done, uint32_t total) { supervisor.progress(done, total); };
  app::ConvertResult result;
  supervisor.run([&] { result = app::run_convert_job(job); }, progress);
  pyb::dict out;
  out["output"] = dst;
  out["levels"] = result.stats.levels;
  out["bricks"] = result.stats.bricks;
  out["empty_bricks"] = result.stats.empty_bricks;
  out["input_bytes"] = result.stats.input_bytes;
  out["output_bytes"] = result.stats.output_bytes;
  out["channels"] = result.channels;
  return out;
}

pyb::dict export_(const std::string& src, const std::string& dst, std::optional<uint32_t> level,
                  std::optional<std::string> format, std::optional<int> zarr_version, pyb::object chunk,
                  pyb::object shard, std::optional<std::string> compressor, std::optional<int> clevel,
                  std::optional<uint32_t> levels, std::optional<std::string> name, bool force, pyb::object progress) {
  app::ExportJob job;
  job.input = src, job.output = dst;
  job.format = format.value_or("");
  std::string out_name = dst;
  while (out_name.size() > 1 && out_name.back() == '/') out_name.pop_back();
  const bool zarr_name = out_name.size() >= 5 && out_name.compare(out_name.size() - 5, 5, ".zarr") == 0;
  const std::string resolved = job.format.empty() ? (zarr_name ? "ome-zarr" : "raw") : job.format;
  if (resolved == "raw") {
    const std::pair<const char*, bool> zarr_only[] = {
        {"zarr_version", bool(zarr_version)}, {"chunk", !chunk.is_none()}, {"shard", !shard.is_none()},
        {"compressor", bool(compressor)}, {"clevel", bool(clevel)}, {"levels", bool(levels)}, {"name", bool(name)}};
    for (const auto& [key, given] : zarr_only)
      if (given) throw Error(std::string(key) + " is an option of format='ome-zarr' (the output is raw)");
  } else if (resolved == "ome-zarr" && level) {
    throw Error("level picks the level of a raw export; OME-Zarr writes every level (levels=N keeps the first N)");
  }
  if (levels && *levels == 0) throw Error("levels needs N >= 1");
  job.level = level.value_or(0);
  job.zarr_version = zarr_version.value_or(2);
  if (!chunk.is_none()) job.chunk = xyz_of(chunk, "chunk");
  if (!shard.is_none()) job.shard = xyz_of(shard, "shard");
  job.compressor = compressor.value_or("");
  job.clevel = clevel;
  job.levels = levels.value_or(0);
  job.name = name.value_or("");
  job.force = force;
  Supervisor supervisor;
  job.progress = [&](uint64_t done, uint64_t total) { supervisor.progress(done, total); };
  app::ExportResult result;
  supervisor.run([&] { result = app::run_export_job(job); }, progress);
  pyb::dict out;
  out["output"] = result.output;
  out["format"] = result.zarr ? "ome-zarr" : "raw";
  if (result.zarr) {
    out["levels"] = result.zarr_stats.levels;
    out["chunks"] = result.zarr_stats.chunks;
    out["files"] = result.zarr_stats.files;
    out["output_bytes"] = result.zarr_stats.output_bytes;
  }
  return out;
}

}  // namespace

void add_jobs(pyb::module_& m) {
  m.def("convert", &convert, pyb::arg("src"), pyb::arg("dst"), pyb::kw_only(), pyb::arg("progress") = pyb::none(),
        pyb::arg("force") = false, pyb::arg("dims") = pyb::none(), pyb::arg("dtype") = pyb::none(),
        pyb::arg("spacing") = pyb::none(), pyb::arg("channel") = pyb::none(), pyb::arg("timepoint") = pyb::none(),
        pyb::arg("level") = pyb::none(), pyb::arg("pyramid") = "mean", pyb::arg("zstd_level") = 3,
        pyb::arg("allow_truncated") = false, "See sparsecast.convert.");
  m.def("export", &export_, pyb::arg("src"), pyb::arg("dst"), pyb::kw_only(), pyb::arg("level") = pyb::none(),
        pyb::arg("format") = pyb::none(), pyb::arg("zarr_version") = pyb::none(), pyb::arg("chunk") = pyb::none(),
        pyb::arg("shard") = pyb::none(), pyb::arg("compressor") = pyb::none(), pyb::arg("clevel") = pyb::none(),
        pyb::arg("levels") = pyb::none(), pyb::arg("name") = pyb::none(), pyb::arg("force") = false,
        pyb::arg("progress") = pyb::none(), "See sparsecast.export.");
}

}  // namespace sparsecast::py
