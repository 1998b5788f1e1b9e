// `convert`, `info` and `export`: the brick file (formats/scv.md) from the command line.
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "scene/option_syntax.hpp"
#include "convert/brick_converter.hpp"
#include "convert/zarr_writer.hpp"
#include "util/atomic_file.hpp"
#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"
#include "maps/residency.hpp"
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
  std::string input, output, dims, type, spacing;
  std::optional<uint32_t> channel, timepoint, pyramid_level;
  std::string pyramid = "mean";
  bool force = false, allow_truncated = false;
  int level = 3;
};

void run_convert(const ConvertCli& o) {
  if (o.output.empty()) throw Error("convert needs -o OUTPUT.scv");
  check_output(o.output, {.inputs = {o.input}, .force = o.force});
  require_utf8(o.input, "the input path '" + o.input + "' (the .scv records it in its JSON metadata)");
  // The header goes in last (it holds the directory's offset): a .scv needs a seekable output.
  struct stat st {};
  if (o.output == "-" || (::stat(o.output.c_str(), &st) == 0 && S_ISFIFO(st.st_mode)))
    throw Error("output '" + o.output + "' is a stream: a .scv file is written with its header last, so it needs a "
                "file (or a character device)");
  if (o.level < 1 || o.level > 19) throw Error("--zstd-level must be 1..19");
  RawReadOptions raw;
  if (!o.dims.empty()) raw.dims = parse_dims(o.dims);
  if (!o.type.empty()) raw.type = parse_voxel_type(o.type);
  if (!o.spacing.empty()) {
    raw.spacing = parse_vec3(o.spacing, "--spacing");
    if (!(raw.spacing.x > 0 && raw.spacing.y > 0 && raw.spacing.z > 0)) throw Error("--spacing must be positive");
  }
  raw.channel = o.channel;
  raw.timepoint = o.timepoint;
  raw.level = o.pyramid_level;
  raw.allow_truncated = o.allow_truncated;
  if (ScvReader::is_scv(o.input)) throw Error("'" + o.input + "' is already a brick file");
  auto source = open_slab_source(o.input, raw);
  const VolumeInfo info = source->info();
  const bool tty = ::isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  int last_report = -1;
  ConvertOptions options;
  options.zstd_level = o.level;
  options.replace_output = o.force;
  options.pyramid = scv::parse_pyramid_reduction(o.pyramid);
  if (!o.spacing.empty()) options.spacing = raw.spacing;
  options.progress = [&](uint32_t done, uint32_t total) {
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double fraction = double(done) / total;
    const double mbps = seconds > 0 ? fraction * info.byte_size() / 1e6 / seconds : 0.0;
    const double eta = fraction > 0 ? seconds * (1 - fraction) / fraction : 0.0;
    const int percent = int(100 * fraction);
    if (tty) {
      if (percent != last_report || done == total)
        std::fprintf(stderr, "\rconvert: %3d%% %8.1f MB/s  ETA %6.1f s ", percent, mbps, eta);
    } else if (percent / 10 != last_report / 10 || done == total) {
      std::fprintf(stderr, "convert: %d%% (%u of %u slices, %.1f MB/s)\n", percent, done, total, mbps);
    }
    last_report = percent;
  };
  const ConvertStats stats = convert_to_scv(*source, o.output, options);
  if (tty) std::fprintf(stderr, "\n");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("wrote %s: %s %s, %u levels (2x2x2 %s), %llu bricks (%llu empty), %.1f MiB -> %.1f MiB (ratio %.2f), "
              "%.2f s, %.1f MB/s, peak RSS %.0f MiB\n",
              o.output.c_str(), format_dims(info.dims).c_str(), std::string(voxel_type_name(info.type)).c_str(),
              stats.levels, scv::pyramid_reduction_name(options.pyramid), (unsigned long long)stats.bricks, (unsigned long long)stats.empty_bricks,
              stats.input_bytes / 1048576.0, stats.output_bytes / 1048576.0,
              double(stats.input_bytes) / double(stats.output_bytes), seconds,
              seconds > 0 ? stats.input_bytes / 1e6 / seconds : 0.0, peak_rss_mib());
}

struct InfoCli {
  std::string input, tf;
  bool json = false;
};

// The file's JSON metadata for `info`; metadata that is not valid (bounded) JSON is reported as a
// warning and shown as null: the volume itself is still readable.
nlohmann::json file_metadata(const ScvReader& reader) {
  if (reader.metadata().empty()) return nullptr;
  try {
    return parse_json(reader.metadata(), "the metadata of the brick file");
  } catch (const Error& e) {
    std::fprintf(stderr, "sparsecast: warning: %s (shown as null)\n", e.what());
    return nullptr;
  }
}

void run_info(const InfoCli& o) {
  const ScvReader reader(o.input);
  const scv::Header& h = reader.header();
  nlohmann::json j = {{"path", o.input},
                      {"dims", h.dims},
                      {"type", voxel_type_name(h.type)},
                      {"brick_shape", h.brick},
                      {"block_size", h.block_size},
                      {"pyramid", scv::pyramid_reduction_name(h.pyramid)},
                      {"spacing", {h.spacing.x, h.spacing.y, h.spacing.z}},
                      {"origin", {h.origin.x, h.origin.y, h.origin.z}},
                      {"value_range", {h.value_min, h.value_max}},
                      {"file_bytes", reader.file_bytes()},
                      {"metadata", file_metadata(reader)},
                      {"levels", nlohmann::json::array()}};
  uint64_t total_bricks = 0, empty_bricks = 0, raw = 0, compressed = 0;
  for (uint32_t l = 0; l < reader.levels().size(); ++l) {
    const auto& lv = reader.levels()[l];
    uint64_t empty = 0;
    for (const auto& b : reader.bricks(l)) empty += b.bytes == 0;
    j["levels"].push_back({{"dims", lv.dims}, {"bricks", lv.brick_count()}, {"empty_bricks", empty},
                           {"bytes", lv.raw_bytes}, {"compressed_bytes", lv.compressed_bytes}});
    total_bricks += lv.brick_count();
    empty_bricks += empty;
    raw += lv.raw_bytes;
    compressed += lv.compressed_bytes;
  }
  j["bricks_total"] = total_bricks;
  j["bricks_empty"] = empty_bricks;
  j["bytes_uncompressed"] = raw;
  j["bytes_compressed"] = compressed;
  j["compression_ratio"] = compressed ? double(raw) / double(compressed) : 0.0;
  if (!o.tf.empty()) {
    // Level-0 bricks that a non-transparent sample can touch: those overlapped by the apron range
    // of an occupied block (the same occupancy test as the GPU pass).
    const auto tf = TransferFunction::parse_option(o.tf);
    const auto mapping = make_value_mapping(h.type, h.value_min, h.value_max, shader::kLutSize);
    const auto lut = build_lut(tf, mapping, shader::kLutSize);
    const auto occupancy = occupancy_map(reader.read_block_ranges(0, mapping), opacity_prefix(lut));
    const auto& lv = reader.levels()[0];
    const std::vector<uint8_t> needed = needed_bricks(occupancy, make_block_grid(lv.dims, h.block_size),
                                                      make_brick_grid(lv.dims, h.brick));
    uint64_t resident = 0, resident_bytes = 0;
    const size_t page = size_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
    for (uint8_t n : needed) resident += n;
    resident_bytes = resident * page;
    j["tf"] = o.tf;
    j["bricks_occupied"] = resident;
    j["bytes_resident"] = resident_bytes;
    j["bytes_dense"] = uint64_t(lv.brick_count()) * page;
    j["occupied_block_fraction"] = occupied_block_fraction(occupancy);
    // The residency report of `render --stats`, for level 0 without a budget.
    j["residency"] = {{"bricks_total", lv.brick_count()}, {"bricks_occupied", resident},
                      {"bricks_resident", resident},  {"bricks_missing", 0},
                      {"bytes_dense", uint64_t(lv.brick_count()) * page}, {"bytes_resident", resident_bytes},
                      {"budget_bytes", nullptr}};
  }
  if (o.json) {
    std::printf("%s", json_text(j).c_str());
    return;
  }
  std::printf("%s: %s %s, spacing %g,%g,%g, values [%g, %g]\n", o.input.c_str(), format_dims(h.dims).c_str(),
              std::string(voxel_type_name(h.type)).c_str(), h.spacing.x, h.spacing.y, h.spacing.z, h.value_min,
              h.value_max);
  if (h.origin.x != 0 || h.origin.y != 0 || h.origin.z != 0)
    std::printf("origin %g,%g,%g\n", h.origin.x, h.origin.y, h.origin.z);
  // What the reader of the original format did beyond dims and type (a scaling applied, a
  // conversion of the sample type), as it wrote it into the metadata.
  if (const auto& meta = j["metadata"]; meta.is_object() && meta.contains("source_metadata")) {
    const auto& notes = meta["source_metadata"].value("notes", nlohmann::json::array());
    if (notes.is_array())
      for (const auto& n : notes)
        if (n.is_string()) std::printf("source: %s\n", n.get<std::string>().c_str());
  }
  std::printf("bricks %ux%ux%u, %zu levels (2x2x2 %s):", h.brick[0], h.brick[1], h.brick[2], reader.levels().size(),
              scv::pyramid_reduction_name(h.pyramid));
  for (const auto& lv : reader.levels()) std::printf(" %s", format_dims(lv.dims).c_str());
  std::printf("\nbricks: %llu total, %llu empty; %.1f MiB uncompressed, %.1f MiB compressed, ratio %.2f\n",
              (unsigned long long)total_bricks, (unsigned long long)empty_bricks, raw / 1048576.0,
              compressed / 1048576.0, compressed ? double(raw) / double(compressed) : 0.0);
  if (!o.tf.empty())
    std::printf("under %s: %llu of %zu level-0 bricks resident, %.1f MiB of %.1f MiB dense (%.1f%%)\n", o.tf.c_str(),
                (unsigned long long)j["bricks_occupied"].get<uint64_t>(), reader.levels()[0].brick_count(),
                j["bytes_resident"].get<uint64_t>() / 1048576.0, j["bytes_dense"].get<uint64_t>() / 1048576.0,
                100.0 * j["bytes_resident"].get<double>() / j["bytes_dense"].get<double>());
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

void export_raw(const ExportCli& o) {
  const ScvReader reader(o.input);
  if (o.level >= reader.levels().size())
    throw Error("level " + std::to_string(o.level) + " does not exist (the file has " +
                std::to_string(reader.levels().size()) + ")");
  AtomicFile out(o.output, o.force);
  const auto& lv = reader.levels()[o.level];
  for (uint32_t bz = 0; bz < lv.bricks[2]; ++bz) {
    const auto slab = reader.read_brick_slab(o.level, bz);
    out.write(slab.data(), slab.size());
  }
  out.commit();
  std::printf("wrote %s (%s %s, level %u)\n", o.output.c_str(), format_dims(lv.dims).c_str(),
              std::string(voxel_type_name(reader.header().type)).c_str(), o.level);
}

void export_zarr(const ExportCli& o, const std::string& output) {
  ZarrExportOptions z;
  z.name = o.name.empty() ? std::filesystem::path(o.input).stem().string() : o.name;
  require_utf8(z.name, o.name.empty() ? "the input's file name (the default --name)" : "--name");  // before any work
  const ScvReader reader(o.input);
  z.zarr_version = o.zarr_version;
  if (!o.chunk.empty()) z.chunk = parse_shape(o.chunk, "--chunk");
  if (!o.shard.empty()) z.shard = parse_shape(o.shard, "--shard");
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
  if (o.levels_opt && o.levels_opt->count() > 0 && o.levels == 0) throw Error("--levels needs N >= 1");
  z.max_levels = o.levels;
  z.replace_output = o.force;
  const bool tty = ::isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  int last_report = -1;
  z.progress = [&](uint64_t done, uint64_t total) {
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
  const ZarrExportStats stats = export_ome_zarr(reader, output, z);
  if (tty) std::fprintf(stderr, "\n");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("wrote %s: OME-Zarr %s (Zarr v%d, %s), %u levels, %llu chunks (%llu empty, not stored), %llu files, "
              "%.1f MiB -> %.1f MiB (ratio %.2f), %.2f s, %.1f MB/s, peak RSS %.0f MiB\n",
              output.c_str(), o.zarr_version == 3 ? "0.5" : "0.4", o.zarr_version, comp.c_str(), stats.levels,
              (unsigned long long)stats.chunks, (unsigned long long)stats.empty_chunks,
              (unsigned long long)stats.files, stats.input_bytes / 1048576.0, stats.output_bytes / 1048576.0,
              stats.output_bytes ? double(stats.input_bytes) / double(stats.output_bytes) : 0.0, seconds,
              seconds > 0 ? stats.input_bytes / 1e6 / seconds : 0.0, peak_rss_mib());
}

void run_export(const ExportCli& o) {
  if (o.output.empty()) throw Error("export needs -o OUTPUT.raw or OUTPUT.zarr");
  const std::string output = strip_slashes(o.output);
  std::string format = o.format;
  if (format.empty()) format = ends_with(output, ".zarr") ? "ome-zarr" : "raw";  // .zarr and .ome.zarr
  if (format == "raw") {
    for (const CLI::Option* opt : {o.zarr_opt, o.chunk_opt, o.shard_opt, o.compressor_opt, o.clevel_opt, o.levels_opt,
                                   o.name_opt})
      if (opt && opt->count() > 0)
        throw Error(opt->get_name() + " is an option of --format ome-zarr (the output is raw)");
    check_output(o.output, {.inputs = {o.input}, .force = o.force});
    return export_raw(o);
  }
  if (format != "ome-zarr") throw Error("--format must be raw or ome-zarr, got '" + format + "'");
  if (o.level_opt && o.level_opt->count() > 0)
    throw Error("--level picks the level of a raw export; OME-Zarr writes every level (--levels N keeps the first N)");
  check_output(output, {.inputs = {o.input}, .force = o.force, .directory = true});
  export_zarr(o, output);
}

}  // namespace

void add_convert_commands(CLI::App& app) {
  auto c = std::make_shared<ConvertCli>();
  CLI::App* convert = app.add_subcommand("convert", "Convert a volume (raw, NRRD, TIFF, NIfTI, OpenVDB, OME-Zarr) to a bricked, compressed .scv file");
  convert->add_option("input", c->input, "Input volume: raw, NRRD (raw/gzip), TIFF file or directory of TIFF slices, NIfTI-1/2 (.nii, .nii.gz), "
                      "OpenVDB (.vdb), Zarr v2/v3 array or OME-Zarr 0.4/0.5 group (a directory)")->required();
  convert->add_option("-o,--output", c->output, "Output .scv file")->required();
  convert->add_option("--dims", c->dims, "Raw dimensions WxHxD");
  convert->add_option("--type", c->type, "Raw voxel type");
  convert->add_option("--spacing", c->spacing, "Voxel spacing X,Y,Z (overrides an OME-TIFF's physical sizes)");
  convert->add_option("--channel", c->channel, "Channel of a multi-channel OME-TIFF or OME-Zarr to convert (0-based)");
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
  convert->callback([c] { run_convert(*c); });

  auto i = std::make_shared<InfoCli>();
  CLI::App* info = app.add_subcommand("info", "Describe a .scv file (and its residency under a transfer function)");
  info->add_option("input", i->input, "Brick file")->required();
  info->add_flag("--json", i->json, "JSON output");
  info->add_option("--tf", i->tf, "Transfer function: bricks and bytes that would be resident");
  info->callback([i] { run_info(*i); });

  auto e = std::make_shared<ExportCli>();
  CLI::App* exp = app.add_subcommand("export", "Write one level of a .scv file back as raw, or all levels as OME-Zarr");
  exp->add_option("input", e->input, "Brick file")->required();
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
