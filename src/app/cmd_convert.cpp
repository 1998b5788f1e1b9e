// `convert` (with `info` and `export` registered beside it): the brick file (formats/scv.md) from
// the command line.
#include <tbb/global_control.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "app/convert_jobs.hpp"
#include "app/report.hpp"
#include "scene/option_syntax.hpp"
#include "convert/brick_converter.hpp"
#include "convert/zarr_writer.hpp"
#include "util/atomic_file.hpp"
#include "util/progress.hpp"
#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"
#include "util/json_input.hpp"
#include "maps/residency.hpp"
#include "core/synth.hpp"
#include "core/transfer_function.hpp"
#include "io/scv_reader.hpp"
#include "shared_types.h"

namespace sparsecast::app {
namespace {

struct ConvertCli {
  std::vector<std::string> inputs;
  std::string output, dims, type, spacing;
  std::optional<uint32_t> channel, timepoint, pyramid_level;
  std::string pyramid = "mean";
  bool force = false, allow_truncated = false, stats = false;
  int level = 3;
  uint32_t threads = 0;
};

std::string shape_of(const VolumeInfo& info) {
  return format_dims(info.dims) + " " + std::string(voxel_type_name(info.type));
}

}  // namespace

std::string file_stem(std::string path) {
  while (path.size() > 1 && path.back() == '/') path.pop_back();
  std::filesystem::path p = std::filesystem::path(path).filename();
  static const char* kExtensions[] = {".gz", ".tif", ".tiff", ".ome", ".nii", ".nrrd", ".nhdr", ".raw",
                                      ".zarr", ".vdb", ".btf", ".tf8", ".scv"};
  for (bool stripped = true; stripped && p.has_extension();) {
    stripped = false;
    for (const char* e : kExtensions)
      if (p.extension() == e && p.stem() != "") {
        p = p.stem();
        stripped = true;
        break;
      }
  }
  return p.string();
}

ChannelInputs channel_inputs(const ConvertJob& o, VolumeInfo& info) {
  const RawReadOptions& raw = o.raw;
  const auto open = [raw](const std::string& path, std::optional<uint32_t> channel) {
    RawReadOptions r = raw;
    r.channel = channel;
    return open_slab_source(path, r);
  };
  if (o.inputs.size() > 1 && o.raw.channel)
    throw Error("--channel picks a channel of one input; the " + std::to_string(o.inputs.size()) +
                " inputs of this convert are each one channel");
  auto first = std::make_shared<std::unique_ptr<SlabSource>>(open(o.inputs[0], o.raw.channel));
  info = (*first)->info();
  ChannelInputs in;
  const auto first_then = [first](std::function<std::unique_ptr<SlabSource>(uint32_t)> rest) {
    return [first, rest](uint32_t c) { return c == 0 && *first ? std::move(*first) : rest(c); };
  };
  if (o.inputs.size() > 1) {
    if (o.inputs.size() > kMaxChannels)
      throw Error(std::to_string(o.inputs.size()) + " inputs: a brick file holds at most " +
                  std::to_string(kMaxChannels) + " channels");
    // Every input opened (headers only) and compared up front, so that a mismatch costs nothing.
    std::string description = std::to_string(o.inputs.size()) + " inputs as channels:";
    for (size_t i = 0; i < o.inputs.size(); ++i) {
      const auto source = i == 0 ? nullptr : open(o.inputs[i], std::nullopt);
      const SlabSource& s = i == 0 ? **first : *source;
      if (s.channel_count() > 1)
        throw Error("'" + o.inputs[i] + "' has " + std::to_string(s.channel_count()) +
                    " channels; each of several inputs must be one channel (convert it alone)");
      if (s.info().dims != info.dims || s.info().type != info.type) {
        const bool dims = s.info().dims != info.dims;
        throw Error("'" + o.inputs[i] + "' is " + shape_of(s.info()) + " but '" + o.inputs[0] + "' is " +
                    shape_of(info) + ": the inputs of one convert are the channels of one volume and need the same " +
                    (dims ? "dimensions" : "voxel type"));
      }
      const Vec3 a = s.info().spacing, b = info.spacing;
      if (a.x != b.x || a.y != b.y || a.z != b.z)
        std::fprintf(stderr, "sparsecast: warning: the spacing of '%s' (%g,%g,%g) differs from that of '%s' (%g,%g,%g); "
                     "the first input's is kept\n", o.inputs[i].c_str(), a.x, a.y, a.z, o.inputs[0].c_str(), b.x, b.y, b.z);
      description += " " + s.description() + (i + 1 < o.inputs.size() ? ";" : "");
      ChannelDisplay d;
      d.name = file_stem(o.inputs[i]);
      in.display.push_back(d);
    }
    in.count = uint32_t(o.inputs.size());
    in.description = description;
    in.open = first_then([o, open](uint32_t c) { return open(o.inputs[c], std::nullopt); });
    return in;
  }
  in.count = (*first)->channel_count();
  if (in.count > kMaxChannels)  // the sources refuse more; a guard for any other
    throw Error("'" + o.inputs[0] + "' has " + std::to_string(in.count) + " channels; a brick file holds at most " +
                std::to_string(kMaxChannels) + " (--channel N converts one)");
  const std::vector<ChannelDisplay> display = (*first)->channel_display();
  // One channel: "channels" in the metadata only where the file said something about it (a
  // single-channel input converts exactly as before channels existed).
  const bool said = std::any_of(display.begin(), display.end(), [](const ChannelDisplay& d) {
    return !d.name.empty() || d.color || d.window || !d.visible;
  });
  if (in.count > 1 || said) in.display = display;
  in.open = first_then([o, open](uint32_t c) { return open(o.inputs[0], c); });
  return in;
}

ConvertResult run_convert_job(const ConvertJob& o) {
  if (o.inputs.empty()) throw Error("convert needs an input (or several, one per channel)");
  if (o.output.empty()) throw Error("convert needs -o OUTPUT.scv");
  check_output(o.output, {.inputs = o.inputs, .force = o.force});
  for (const std::string& input : o.inputs)
    require_utf8(input, "the input path '" + input + "' (the .scv records it in its JSON metadata)");
  // The header goes in last (it holds the directory's offset): a .scv needs a seekable output.
  struct stat st {};
  if (o.output == "-" || (::stat(o.output.c_str(), &st) == 0 && S_ISFIFO(st.st_mode)))
    throw Error("output '" + o.output + "' is a stream: a .scv file is written with its header last, so it needs a "
                "file (or a character device)");
  if (o.zstd_level < 1 || o.zstd_level > 19) throw Error("--zstd-level must be 1..19");
  if (o.spacing && !(o.spacing->x > 0 && o.spacing->y > 0 && o.spacing->z > 0))
    throw Error("--spacing must be positive");
  for (const std::string& input : o.inputs)
    if (ScvReader::is_scv(input)) throw Error("'" + input + "' is already a brick file");
  ConvertJob job = o;
  if (o.spacing) job.raw.spacing = *o.spacing;
  ConvertResult result;
  ChannelInputs inputs = channel_inputs(job, result.info);
  result.channels = inputs.count;
  if (o.opened) o.opened(result.info, inputs.count);
  ConvertOptions options;
  options.zstd_level = o.zstd_level;
  options.replace_output = o.force;
  options.pyramid = o.pyramid;
  options.spacing = o.spacing;
  options.progress = o.progress;
  if (mpi::distributed())
    result.stats = convert_channels_to_scv_ranks(inputs, o.output, options, &result.ranks);
  else
    result.stats = convert_channels_to_scv(inputs, o.output, options);
  return result;
}

namespace {

void run_convert(const ConvertCli& o) {
  ConvertJob job;
  job.inputs = o.inputs;
  job.output = o.output;
  if (!o.dims.empty()) job.raw.dims = parse_dims(o.dims);
  if (!o.type.empty()) job.raw.type = parse_voxel_type(o.type);
  if (!o.spacing.empty()) job.spacing = parse_vec3(o.spacing, "--spacing");
  job.raw.channel = o.channel;
  job.raw.timepoint = o.timepoint;
  job.raw.level = o.pyramid_level;
  job.raw.allow_truncated = o.allow_truncated;
  job.force = o.force;
  job.zstd_level = o.level;
  job.pyramid = scv::parse_pyramid_reduction(o.pyramid);
  // --threads N: at most N workers (per rank); 0: every core, under mpirun this rank's share of the
  // cores it may use (mpi::default_threads).
  std::optional<tbb::global_control> threads;
  const int shared = mpi::distributed() ? mpi::default_threads() : 0;
  if (o.threads || shared) threads.emplace(tbb::global_control::max_allowed_parallelism, o.threads ? o.threads : shared);
  const auto start = std::chrono::steady_clock::now();
  std::optional<ProgressLine> progress;  // from the opened inputs; under mpirun rank 0's, of all ranks
  job.opened = [&](const VolumeInfo& info, uint32_t channels) {
    if (mpi::rank() == 0) progress.emplace("convert", double(info.byte_size()) * channels);
  };
  job.progress = [&](uint32_t done, uint32_t total) {
    if (progress) progress->update(done, total);
  };
  const ConvertResult result = run_convert_job(job);
  const ConvertStats& stats = result.stats;
  const VolumeInfo& info = result.info;
  if (progress) progress->finish();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (mpi::rank() != 0) return;
  const std::string channels = result.channels > 1 ? " x " + std::to_string(result.channels) + " channels" : "";
  std::printf("wrote %s: %s %s%s, %u levels (2x2x2 %s), %llu bricks (%llu empty), %.1f MiB -> %.1f MiB (ratio %.2f), "
              "%.2f s, %.1f MB/s, peak RSS %.0f MiB\n",
              o.output.c_str(), format_dims(info.dims).c_str(), std::string(voxel_type_name(info.type)).c_str(),
              channels.c_str(), stats.levels, scv::pyramid_reduction_name(job.pyramid),
              (unsigned long long)stats.bricks, (unsigned long long)stats.empty_bricks,
              stats.input_bytes / 1048576.0, stats.output_bytes / 1048576.0,
              double(stats.input_bytes) / double(stats.output_bytes), seconds,
              seconds > 0 ? stats.input_bytes / 1e6 / seconds : 0.0, peak_rss_mib());
  if (o.stats) print_rank_figures(result, seconds);
}

}  // namespace

void add_convert_commands(CLI::App& app) {
  auto c = std::make_shared<ConvertCli>();
  CLI::App* convert = app.add_subcommand("convert", "Convert a volume (raw, NRRD, TIFF, NIfTI, OpenVDB, OME-Zarr) to a bricked, compressed .scv file");
  // A bad synth: spec is a usage error (exit 2), before anything is opened.
  convert->add_option("input", c->inputs, "Input volume: raw, NRRD (raw/gzip), TIFF file or directory of TIFF slices, NIfTI-1/2 (.nii, .nii.gz), "
                      "OpenVDB (.vdb), Zarr v2/v3 array or OME-Zarr 0.4/0.5 group (a directory); every channel of it is kept. Several inputs of equal size and type: one channel each, named after its file. "
                      "synth:SHAPE:WxHxD[:TYPE][:seed=N][:occupancy=F] (e.g. synth:heart:8192x8192x8192:uint8; shapes shells, blobs, noise, heart; type uint8 unless given): the volume `sparsecast synth` writes, generated in convert's threads, no raw file")->required()->check(synth_spec_error);
  convert->add_option("-o,--output", c->output, "Output .scv file")->required();
  convert->add_option("--dims", c->dims, "Raw dimensions WxHxD");
  convert->add_option("--type", c->type, "Raw voxel type");
  convert->add_option("--spacing", c->spacing, "Voxel spacing X,Y,Z (overrides an OME-TIFF's physical sizes)");
  convert->add_option("--channel", c->channel, "Convert only this channel of a multi-channel OME-TIFF, OME-Zarr or 5D NIfTI (0-based; default: every channel)");
  convert->add_option("--timepoint", c->timepoint, "Timepoint of an OME-TIFF, OME-Zarr or 4D NIfTI to convert (0-based; default 0)");
  convert->add_option("--level", c->pyramid_level, "Dataset (resolution level) of an OME-Zarr multiscale to convert (0-based; default 0, the full resolution)");
  convert->add_flag("--allow-truncated", c->allow_truncated,
                    "A multi-page TIFF cut short: convert the pages before the first that is cut, with a warning "
                    "naming how many slices were read (default: an error)");
  convert->add_option("--pyramid", c->pyramid,
                      "Coarser levels from 2x2x2 voxels: mean (a faithful preview) or max (each coarse voxel is at least "
                      "every voxel it covers, so a coarse stand-in keeps thin bright features visible)")
      ->capture_default_str();
  convert->add_option("--zstd-level", c->level, "zstd compression level of the bricks (block summaries: level 1)")
      ->capture_default_str();
  convert->add_flag("--force", c->force, "Overwrite an existing output");
  convert->add_option("--threads", c->threads,
                      "Worker threads (under mpirun: per rank); 0: the cores this process may use (mpirun: / ranks here)")
      ->capture_default_str();
  convert->add_flag("--stats", c->stats,
                    "After the summary line, one line per rank (one under mpirun -np N): bytes of the input read, "
                    "slices, bricks written, seconds; under mpirun also its threads and seconds by phase");
  convert->callback([c] { run_convert(*c); });

  add_info_command(app);    // cmd_info.cpp
  add_export_command(app);  // cmd_export.cpp
}

}  // namespace sparsecast::app
