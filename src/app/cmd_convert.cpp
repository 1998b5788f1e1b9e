// `convert`, `info` and `export`: the brick file (formats/scv.md) from the command line.
#include <sys/resource.h>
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

double peak_rss_mib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;  // ru_maxrss is in KiB on Linux
}

struct ConvertCli {
  std::vector<std::string> inputs;
  std::string output, dims, type, spacing;
  std::optional<uint32_t> channel, timepoint, pyramid_level;
  std::string pyramid = "mean";
  bool force = false, allow_truncated = false, stats = false;
  int level = 3;
  uint32_t threads = 0;
};

// A channel's name from its input's file name: the name without its volume extensions
// ("nuclei.ome.tif" and "nuclei.nii.gz" are "nuclei").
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

std::string shape_of(const VolumeInfo& info) {
  return format_dims(info.dims) + " " + std::string(voxel_type_name(info.type));
}

// What a convert turns into channels: every channel of its one input (unless --channel picks one),
// or its several inputs, each one channel named after its file.
// `info`: channel 0's dimensions and type.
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

}  // namespace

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

struct ExportCli {
  std::string input, output;
  uint32_t level = 0;
  bool force = false;
  std::string format, chunk, shard, compressor, name;
  int zarr_version = 2;
  std::optional<int> clevel;
  uint32_t levels = 0;
  // Which options were given (CLI11 counts), to refuse those that do not apply to the format.
  const CLI::Option *level_opt = nullptr, *zarr_opt = nullptr, *chunk_opt = nullptr, *shard_opt = nullptr,
                    *compressor_opt = nullptr, *clevel_opt = nullptr, *levels_opt = nullptr, *name_opt = nullptr;
};

std::string strip_slashes(std::string path) {
  while (path.size() > 1 && path.back() == '/') path.pop_back();
  return path;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// "X,Y,Z" positive integers (voxels, x first as everywhere in sparsecast).
Dims parse_shape(const std::string& text, const char* option) {
  Dims d{};
  size_t start = 0;
  for (int i = 0; i < 3; ++i) {
    const size_t comma = text.find(',', start);
    const std::string part = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    char* end = nullptr;
    const unsigned long long v = part.empty() || part[0] == '-' ? 0 : std::strtoull(part.c_str(), &end, 10);
    if ((i == 2) != (comma == std::string::npos) || part.empty() || end != part.c_str() + part.size() || v < 1 ||
        v > (1ull << 31))
      throw Error(std::string(option) + " needs three positive integers X,Y,Z, got '" + text + "'");
    d[i] = uint32_t(v);
    start = comma + 1;
  }
  return d;
}

ExportResult export_raw(const ExportJob& o, const std::string& scv, const std::string& output) {
  const ScvReader reader(scv);
  if (o.level >= reader.levels().size())
    throw Error("level " + std::to_string(o.level) + " does not exist (the file has " +
                std::to_string(reader.levels().size()) + ")");
  AtomicFile out(output, replace_if(o.force));
  const auto& lv = reader.levels()[o.level];
  // Several channels: channel after channel (C, z, y, x with x fastest, numpy's CZYX order).
  const uint32_t C = reader.channel_count();
  const uint64_t total = uint64_t(C) * lv.dims[0] * lv.dims[1] * lv.dims[2] * voxel_size(reader.header().type);
  uint64_t done = 0;
  for (uint32_t c = 0; c < C; ++c)
    for (uint32_t bz = 0; bz < lv.bricks[2]; ++bz) {
      const auto slab = reader.read_brick_slab(o.level, bz, c);
      out.write(slab.data(), slab.size());
      done += slab.size();
      if (o.progress) o.progress(done, total);
    }
  out.commit();
  ExportResult r;
  r.output = output;
  r.dims = lv.dims;
  r.type = reader.header().type;
  r.channels = C;
  return r;
}

ExportResult export_zarr(const ExportJob& o, const std::string& scv, const std::string& output) {
  ZarrExportOptions z;
  z.name = o.name.empty() ? file_stem(o.input) : o.name;
  require_utf8(z.name, o.name.empty() ? "the input's file name (the default --name)" : "--name");  // before any work
  const ScvReader reader(scv);
  z.zarr_version = o.zarr_version;
  z.chunk = o.chunk;
  z.shard = o.shard;
  // Defaults: v2 blosc(zstd, clevel 2, byte shuffle), as numcodecs/zarr-python users expect a
  // blosc store; v3 the plain zstd codec (level 3), which every v3 implementation has. c-blosc
  // runs zstd at level 2 * clevel - 1, so blosc clevel 2 is zstd level 3, the .scv bricks' level
  // (clevel 3, zstd 5, took 1.8x the CPU for 3-6 % smaller chunks: 0.46x convert's speed).
  const std::string comp = o.compressor.empty() ? (o.zarr_version == 3 ? "zstd" : "blosc") : o.compressor;
  if (comp == "blosc") z.codec.kind = zarr::Compressor::Blosc;
  else if (comp == "zstd") z.codec.kind = zarr::Compressor::Zstd;
  else if (comp == "zlib") z.codec.kind = zarr::Compressor::Zlib;
  else if (comp == "gzip") z.codec.kind = zarr::Compressor::Gzip;
  else if (comp == "none") z.codec.kind = zarr::Compressor::None;
  else throw Error("--compressor must be blosc, zstd, zlib, gzip or none, got '" + comp + "'");
  const bool deflate = z.codec.kind == zarr::Compressor::Zlib || z.codec.kind == zarr::Compressor::Gzip;
  z.codec.level = o.clevel.value_or(deflate ? 6 : z.codec.kind == zarr::Compressor::Blosc ? 2 : 3);
  z.codec.blosc_cname = "zstd";
  z.codec.blosc_shuffle = 1;
  z.max_levels = o.levels;
  z.replace_output = o.force;
  z.progress = o.progress;
  ExportResult r;
  r.zarr = true;
  r.output = output;
  r.compressor = comp;
  r.zarr_stats = export_ome_zarr(reader, output, z);
  return r;
}

// The brick file an export reads: its input, or for any other input (NIfTI, TIFF, Zarr...) that
// input converted (every channel, convert's defaults) into a scratch folder beside the output
// (in $TMPDIR for a stream output), removed when the export ends, fails or is interrupted
// (AtomicDirectory, never committed).
struct BrickFile {
  std::unique_ptr<AtomicDirectory> scratch;
  std::string path;
};
BrickFile brick_file_of(const std::string& input, const std::string& output) {
  BrickFile b;
  if (ScvReader::is_scv(input)) {
    b.path = input;
    return b;
  }
  if (mpi::distributed())
    throw Error("under mpirun, export reads a brick file: convert '" + input + "' first (mpirun ... sparsecast convert " +
                input + " -o IN.scv), then export IN.scv");
  ConvertJob c;
  c.inputs = {input};
  VolumeInfo info;
  ChannelInputs inputs = channel_inputs(c, info);  // opens it: a bad input fails here
  const std::string base = output_kind(output) == OutputKind::kStream
                               ? (std::filesystem::temp_directory_path() / "sparsecast-export").string()
                               : strip_slashes(output) + ".convert";
  b.scratch = std::make_unique<AtomicDirectory>(base);
  b.path = b.scratch->temp_path() + "/input.scv";
  ConvertOptions options;
  ProgressLine progress("convert", double(info.byte_size()) * inputs.count, {.tenths = false, .delay_s = 1.0});
  options.progress = [&](uint32_t done, uint32_t total) { progress.update(done, total); };
  convert_channels_to_scv(inputs, b.path, options);
  return b;
}

}  // namespace

ExportResult run_export_job(const ExportJob& o) {
  if (o.output.empty()) throw Error("export needs -o OUTPUT.raw or OUTPUT.zarr");
  const std::string output = strip_slashes(o.output);
  std::string format = o.format;
  if (format.empty()) format = ends_with(output, ".zarr") ? "ome-zarr" : "raw";  // .zarr and .ome.zarr
  if (format == "raw") {
    if (mpi::distributed()) throw Error("a raw export is one file written in order: run it without mpirun");
    check_output(o.output, {.inputs = {o.input}, .force = o.force});
    const BrickFile scv = brick_file_of(o.input, o.output);
    return export_raw(o, scv.path, o.output);
  }
  if (format != "ome-zarr") throw Error("--format must be raw or ome-zarr, got '" + format + "'");
  check_output(output, {.inputs = {o.input}, .force = o.force, .directory = true});
  const BrickFile scv = brick_file_of(o.input, output);
  return export_zarr(o, scv.path, output);
}

namespace {

void run_export(const ExportCli& o) {
  ExportJob job;
  job.input = o.input;
  job.output = o.output;
  job.format = o.format;
  const std::string output = strip_slashes(o.output);
  const std::string format = o.format.empty() ? (ends_with(output, ".zarr") ? "ome-zarr" : "raw") : o.format;
  if (format == "raw") {
    for (const CLI::Option* opt : {o.zarr_opt, o.chunk_opt, o.shard_opt, o.compressor_opt, o.clevel_opt, o.levels_opt,
                                   o.name_opt})
      if (opt && opt->count() > 0)
        throw Error(opt->get_name() + " is an option of --format ome-zarr (the output is raw)");
  } else if (format == "ome-zarr" && o.level_opt && o.level_opt->count() > 0) {
    throw Error("--level picks the level of a raw export; OME-Zarr writes every level (--levels N keeps the first N)");
  }
  job.level = o.level;
  job.zarr_version = o.zarr_version;
  if (!o.chunk.empty()) job.chunk = parse_shape(o.chunk, "--chunk");
  if (!o.shard.empty()) job.shard = parse_shape(o.shard, "--shard");
  job.compressor = o.compressor;
  job.clevel = o.clevel;
  if (o.levels_opt && o.levels_opt->count() > 0 && o.levels == 0) throw Error("--levels needs N >= 1");
  job.levels = o.levels;
  job.name = o.name;
  job.force = o.force;
  const bool tty = ::isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  int last_report = -1;
  if (format == "ome-zarr" && mpi::rank() == 0)  // under mpirun: rank 0's share
    job.progress = [&](uint64_t done, uint64_t total) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      const double fraction = total ? double(done) / double(total) : 1.0;
      const double mbps = seconds > 0 ? done / 1e6 / seconds : 0.0;
      const int percent = int(100 * fraction);
      if (tty) {
        if (percent != last_report || done == total)
          std::fprintf(stderr, "\rexport: %3d%% %8.1f of %.1f MB, %8.1f MB/s ", percent, done / 1e6, total / 1e6, mbps);
      } else if (done == total) {
        // Not a terminal: the final line only, so that a failure's stderr is its one error line.
        std::fprintf(stderr, "export: %d%% (%.1f of %.1f MB, %.1f MB/s)\n", percent, done / 1e6, total / 1e6, mbps);
      }
      last_report = percent;
    };
  const ExportResult r = run_export_job(job);
  if (mpi::rank() != 0) return;
  if (!r.zarr) {
    std::printf("wrote %s (%s %s%s, level %u)\n", r.output.c_str(), format_dims(r.dims).c_str(),
                std::string(voxel_type_name(r.type)).c_str(),
                r.channels > 1 ? (" x " + std::to_string(r.channels) + " channels, channel after channel").c_str() : "",
                o.level);
    return;
  }
  if (tty) std::fprintf(stderr, "\n");
  const ZarrExportStats& stats = r.zarr_stats;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("wrote %s: OME-Zarr %s (Zarr v%d, %s), %u levels, %llu chunks (%llu empty, not stored), %llu files, "
              "%.1f MiB -> %.1f MiB (ratio %.2f), %.2f s, %.1f MB/s, peak RSS %.0f MiB\n",
              r.output.c_str(), o.zarr_version == 3 ? "0.5" : "0.4", o.zarr_version, r.compressor.c_str(), stats.levels,
              (unsigned long long)stats.chunks, (unsigned long long)stats.empty_chunks,
              (unsigned long long)stats.files, stats.input_bytes / 1048576.0, stats.output_bytes / 1048576.0,
              stats.output_bytes ? double(stats.input_bytes) / double(stats.output_bytes) : 0.0, seconds,
              seconds > 0 ? stats.input_bytes / 1e6 / seconds : 0.0, peak_rss_mib());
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

  add_info_command(app);  // cmd_info.cpp

  auto e = std::make_shared<ExportCli>();
  CLI::App* exp = app.add_subcommand("export", "Write one level of a .scv file (or of any input, converted first) back as raw, or all levels as OME-Zarr");
  exp->add_option("input", e->input, "Brick file, or any input convert reads (converted first into a temporary "
                                     "brick file beside the output, removed after)")->required();
  exp->add_option("-o,--output", e->output, "Output raw file, or OME-Zarr directory (.zarr, .ome.zarr)")->required();
  exp->add_option("--format", e->format, "raw or ome-zarr (default: ome-zarr for a .zarr name, else raw)");
  e->level_opt = exp->add_option("--level", e->level, "Pyramid level (raw)")->capture_default_str();
  e->zarr_opt = exp->add_option("--zarr-version", e->zarr_version,
                                "OME-Zarr: 2 (OME-NGFF 0.4, Zarr v2) or 3 (OME-NGFF 0.5, Zarr v3 with sharding)")
                    ->capture_default_str();
  e->chunk_opt = exp->add_option("--chunk", e->chunk, "OME-Zarr chunk X,Y,Z (default: the .scv brick shape)");
  e->shard_opt = exp->add_option("--shard", e->shard, "OME-Zarr v3 shard X,Y,Z, a multiple of the chunk (default: 4 chunks per axis)");
  e->compressor_opt = exp->add_option("--compressor", e->compressor,
                                      "blosc, zstd, zlib (v2), gzip or none (default: v2 blosc zstd+shuffle, v3 zstd)");
  e->clevel_opt = exp->add_option("--clevel", e->clevel, "Compression level (default 3; zlib/gzip 6)");
  e->levels_opt = exp->add_option("--levels", e->levels, "OME-Zarr: write only the first N levels (default: all)");
  e->name_opt = exp->add_option("--name", e->name, "OME-Zarr multiscales name (default: the input's file name)");
  exp->add_flag("--force", e->force, "Overwrite an existing output");
  exp->callback([e] { run_export(*e); });
}

}  // namespace sparsecast::app
