// `export`: one level of a brick file (or of any input, converted first) as raw, or every level
// as OME-Zarr (formats/scv.md, docs/usage.md).
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>

#include "app/cli_common.hpp"
#include "app/convert_jobs.hpp"
#include "convert/zarr_writer.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"
#include "util/progress.hpp"
#include "io/scv_reader.hpp"

namespace sparsecast::app {
namespace {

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

void add_export_command(CLI::App& app) {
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
