// `info`: what a .scv file holds (formats/scv.md), as text or JSON, with its channels and the
// residency under a transfer function; of any other input (io/input.hpp) what convert would write
// from it: the same fields, with the same numbers, where they need no conversion.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "core/transfer_function.hpp"
#include "io/input.hpp"
#include "io/scv_reader.hpp"
#include "maps/block_grid.hpp"
#include "maps/residency.hpp"
#include "shared_types.h"
#include "util/error.hpp"
#include "io/chunk_store.hpp"
#include "io/slab_source.hpp"
#include "convert/zarr_index.hpp"
#include "util/json_input.hpp"

namespace sparsecast::app {
namespace {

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

// Each channel: its name (channel_label), colour (the file's, else the default palette), window
// (the file's, else its value range), value range and visibility. `range_of` null: not read.
nlohmann::json channel_list(const std::vector<ChannelDisplay>& display,
                            const std::function<std::optional<std::pair<double, double>>(uint32_t)>& range_of) {
  const uint32_t C = uint32_t(display.size());
  nlohmann::json out = nlohmann::json::array();
  for (uint32_t c = 0; c < C; ++c) {
    const ChannelDisplay& d = display[c];
    const auto range = range_of(c);
    const Vec3 color = d.color.value_or(default_channel_color(c, C));
    const auto window = d.window ? d.window : range;
    out.push_back({{"name", channel_label(d, c)},
                   {"color", {color.x, color.y, color.z}},
                   {"window", window ? nlohmann::json{window->first, window->second} : nlohmann::json(nullptr)},
                   {"range", range ? nlohmann::json{range->first, range->second} : nlohmann::json(nullptr)},
                   {"visible", d.visible}});
  }
  return out;
}

// The bytes of an input on disk: its file, or every file under its directory (a Zarr store).
uint64_t input_bytes(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(path, ec)) return fs::file_size(path, ec);
  uint64_t total = 0;
  for (auto it = fs::recursive_directory_iterator(path, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec)) total += it->file_size(ec);
  return total;
}

// A brick file: its header, levels, bricks and metadata.
nlohmann::json describe_scv(const ScvReader& reader, const std::string& path) {
  const scv::Header& h = reader.header();
  nlohmann::json j = {{"path", path},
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
  // Bricks and bytes over every channel.
  const uint32_t C = reader.channel_count();
  uint64_t total_bricks = 0, empty_bricks = 0, raw = 0, compressed = 0;
  for (uint32_t l = 0; l < reader.levels().size(); ++l) {
    const auto& lv = reader.levels()[l];
    uint64_t empty = 0;
    for (uint32_t c = 0; c < C; ++c)
      for (const auto& b : reader.bricks(l, c)) empty += b.bytes == 0;
    j["levels"].push_back({{"dims", lv.dims}, {"bricks", uint64_t(lv.brick_count()) * C}, {"empty_bricks", empty},
                           {"bytes", lv.raw_bytes}, {"compressed_bytes", lv.compressed_bytes}});
    total_bricks += uint64_t(lv.brick_count()) * C;
    empty_bricks += empty;
    raw += lv.raw_bytes;
    compressed += lv.compressed_bytes;
  }
  j["channels"] = channel_list(reader.channels(), [&](uint32_t c) { return std::optional(reader.channel_range(c)); });
  j["bricks_total"] = total_bricks;
  j["bricks_empty"] = empty_bricks;
  j["bytes_uncompressed"] = raw;
  j["bytes_compressed"] = compressed;
  j["compression_ratio"] = compressed ? double(raw) / double(compressed) : 0.0;
  if (reader.is_in_place()) {
    uint32_t external = 0;
    for (const auto& lv : reader.levels()) external += lv.external();
    j["in_place"] = {{"location", reader.external_location()}, {"external_levels", external}};
  }
  return j;
}

// Any other input: what `convert` would write from it (brick shape, levels, their bricks and
// bytes: scv_format's rules; spacing, origin, channels and "source_metadata": the source's), and
// the value ranges from its voxels where they can be read whole (io/input.hpp's limit); the
// fields of compression (empty bricks, compressed bytes) only a conversion knows are left out.
nlohmann::json describe_input(const std::string& path) {
  const std::unique_ptr<SlabSource> source = open_slab_source(path, {});
  const VolumeInfo& info = source->info();
  const uint32_t C = source->channel_count();
  const Dims brick = scv::brick_shape_for(info.type);
  const uint32_t level_count = scv::level_count_for(info.dims, brick);
  nlohmann::json meta = {{"source", source->description()}};
  if (const nlohmann::json m = source->metadata(); m.is_object() && !m.empty()) meta["source_metadata"] = m;
  nlohmann::json j = {{"path", path},
                      {"dims", info.dims},
                      {"type", voxel_type_name(info.type)},
                      {"brick_shape", brick},
                      {"block_size", scv::kSummaryBlock},
                      {"pyramid", "mean"},  // convert's default (--pyramid)
                      {"spacing", {info.spacing.x, info.spacing.y, info.spacing.z}},
                      {"origin", {info.origin.x, info.origin.y, info.origin.z}},
                      {"value_range", nullptr},
                      // A URL's size is not listed by a web server: null.
                      {"input_bytes", zarr::is_url(path) ? nlohmann::json(nullptr) : nlohmann::json(input_bytes(path))},
                      {"metadata", meta},
                      {"levels", nlohmann::json::array()}};
  uint64_t total_bricks = 0, raw = 0;
  Dims d = info.dims;
  for (uint32_t l = 0; l < level_count; ++l, d = scv::next_level_dims(d)) {
    uint64_t bricks = C;
    for (int a = 0; a < 3; ++a) bricks *= (d[a] + brick[a] - 1) / brick[a];
    // At most the volume's bytes times C, which check_dense_fits and the sources bound.
    const uint64_t bytes = uint64_t(d[0]) * d[1] * d[2] * voxel_size(info.type) * C;
    j["levels"].push_back({{"dims", d}, {"bricks", bricks}, {"bytes", bytes}});
    total_bricks += bricks;
    raw += bytes;
  }
  j["bricks_total"] = total_bricks;
  j["bytes_uncompressed"] = raw;
  // The value ranges, as convert finds them: finite min and max, per channel and over all.
  std::vector<std::optional<std::pair<double, double>>> ranges(C);
  std::string too_large;
  try {
    check_dense_fits(*source, path, default_dense_limit(), "half this machine's memory");
  } catch (const Error& e) {
    too_large = e.what();
  }
  if (too_large.empty()) {
    const DenseInput in = load_dense_input(path, {}, default_dense_limit(), "half this machine's memory");
    double lo = INFINITY, hi = -INFINITY;
    for (uint32_t c = 0; c < C; ++c) {
      const auto r = value_range(in.channels[c]);
      ranges[c] = std::isfinite(r.first) ? r : std::pair{0.0, 0.0};
      if (std::isfinite(r.first)) lo = std::min(lo, r.first), hi = std::max(hi, r.second);
    }
    j["value_range"] = std::isfinite(lo) ? nlohmann::json{lo, hi} : nlohmann::json{0.0, 0.0};
  } else {
    j["values_not_read"] = too_large;  // too large to read whole: the ranges need a conversion
  }
  j["channels"] = channel_list(source->channel_display(), [&](uint32_t c) { return ranges[c]; });
  return j;
}

void print_info(const nlohmann::json& j, const std::string& tf) {
  const auto dims = j["dims"].get<Dims>();
  const auto sp = j["spacing"], origin = j["origin"];
  std::string values = "values not read";
  if (!j["value_range"].is_null()) {
    char text[96];
    std::snprintf(text, sizeof text, "values [%g, %g]", j["value_range"][0].get<double>(), j["value_range"][1].get<double>());
    values = text;
  }
  std::printf("%s: %s %s, spacing %g,%g,%g, %s\n", j["path"].get<std::string>().c_str(), format_dims(dims).c_str(),
              j["type"].get<std::string>().c_str(), sp[0].get<double>(), sp[1].get<double>(), sp[2].get<double>(),
              values.c_str());
  if (origin[0].get<double>() != 0 || origin[1].get<double>() != 0 || origin[2].get<double>() != 0)
    std::printf("origin %g,%g,%g\n", origin[0].get<double>(), origin[1].get<double>(), origin[2].get<double>());
  const bool scv = j.contains("file_bytes");
  const auto& meta = j["metadata"];
  if (!scv) {
    if (j["input_bytes"].is_null())
      std::printf("input: %s\n", meta["source"].get<std::string>().c_str());
    else
      std::printf("input: %s, %.1f MiB on disk\n", meta["source"].get<std::string>().c_str(),
                  j["input_bytes"].get<double>() / 1048576.0);
    const auto& sm = meta.value("source_metadata", nlohmann::json::object());
    if (sm.contains("chunks")) std::printf("input chunks: %s\n", sm["chunks"].dump().c_str());
    if (j.contains("values_not_read")) std::printf("values not read: %s\n", j["values_not_read"].get<std::string>().c_str());
  }
  // What the reader of the original format did beyond dims and type (a scaling applied, a
  // conversion of the sample type), as it wrote it into the metadata.
  if (meta.is_object() && meta.contains("source_metadata")) {
    const auto& notes = meta["source_metadata"].value("notes", nlohmann::json::array());
    if (notes.is_array())
      for (const auto& n : notes)
        if (n.is_string()) std::printf("source: %s\n", n.get<std::string>().c_str());
  }
  const auto range_text = [](const nlohmann::json& r) {
    if (r.is_null()) return std::string("not read");
    char text[96];
    std::snprintf(text, sizeof text, "[%g, %g]", r[0].get<double>(), r[1].get<double>());
    return std::string(text);
  };
  if (const auto& channels = j["channels"]; channels.size() > 1) {
    std::printf("%zu channels:\n", channels.size());
    for (size_t c = 0; c < channels.size(); ++c) {
      const nlohmann::json& ch = channels[c];
      std::printf("  %zu %s: color %.3g,%.3g,%.3g, window %s, values %s%s\n", c, ch["name"].get<std::string>().c_str(),
                  ch["color"][0].get<double>(), ch["color"][1].get<double>(), ch["color"][2].get<double>(),
                  range_text(ch["window"]).c_str(), range_text(ch["range"]).c_str(),
                  ch["visible"].get<bool>() ? "" : " (hidden)");
    }
  }
  const auto brick = j["brick_shape"];
  std::printf("%sbricks %ux%ux%u, %zu levels (2x2x2 %s):", scv ? "" : "converted: ", brick[0].get<uint32_t>(),
              brick[1].get<uint32_t>(), brick[2].get<uint32_t>(), j["levels"].size(), j["pyramid"].get<std::string>().c_str());
  for (const auto& lv : j["levels"]) std::printf(" %s", format_dims(lv["dims"].get<Dims>()).c_str());
  const double raw = j["bytes_uncompressed"].get<double>();
  if (scv) {
    const double compressed = j["bytes_compressed"].get<double>();
    std::printf("\nbricks: %llu total, %llu empty; %.1f MiB uncompressed, %.1f MiB compressed, ratio %.2f\n",
                (unsigned long long)j["bricks_total"].get<uint64_t>(), (unsigned long long)j["bricks_empty"].get<uint64_t>(),
                raw / 1048576.0, compressed / 1048576.0, j["compression_ratio"].get<double>());
  } else {
    std::printf("\nbricks: %llu total; %.1f MiB uncompressed\n", (unsigned long long)j["bricks_total"].get<uint64_t>(),
                raw / 1048576.0);
  }
  if (!tf.empty())
    std::printf("under %s: %llu of %llu level-0 bricks resident, %.1f MiB of %.1f MiB dense (%.1f%%)\n", tf.c_str(),
                (unsigned long long)j["bricks_occupied"].get<uint64_t>(),
                (unsigned long long)j["residency"]["bricks_total"].get<uint64_t>(),
                j["bytes_resident"].get<uint64_t>() / 1048576.0, j["bytes_dense"].get<uint64_t>() / 1048576.0,
                100.0 * j["bytes_resident"].get<double>() / j["bytes_dense"].get<double>());
}

void run_info(const InfoCli& o) {
  // A Zarr store's residency under a table comes from its in-place index (used, or built first).
  const std::string input = !o.tf.empty() && !ScvReader::is_scv(o.input) && is_zarr_path(o.input)
                                ? ensure_zarr_index(o.input) : o.input;
  if (!ScvReader::is_scv(input)) {
    if (!o.tf.empty())
      throw Error("info --tf counts a brick file's resident bricks from its block summaries: convert '" + o.input +
                  "' first (sparsecast convert " + o.input + " -o OUT.scv)");
    nlohmann::json j = describe_input(o.input);
    if (is_zarr_path(o.input)) {  // where its in-place index is, and whether it is fresh
      const auto [path, state] = zarr_index_state(o.input);
      j["in_place_index"] = {{"path", path}, {"state", state}};
    }
    if (o.json) std::printf("%s", json_text(j).c_str());
    else print_info(j, "");
    if (!o.json && j.contains("in_place_index"))
      std::printf("in-place index: %s (%s)\n", j["in_place_index"]["path"].get<std::string>().c_str(),
                  j["in_place_index"]["state"].get<std::string>().c_str());
    return;
  }
  const ScvReader reader(input);
  nlohmann::json j = describe_scv(reader, input);
  if (!o.tf.empty()) {
    const scv::Header& h = reader.header();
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
  print_info(j, o.tf);
  if (j.contains("in_place"))
    std::printf("in place: %u levels read from %s\n", j["in_place"]["external_levels"].get<uint32_t>(),
                j["in_place"]["location"].get<std::string>().c_str());
}

}  // namespace

void add_info_command(CLI::App& app) {
  auto i = std::make_shared<InfoCli>();
  CLI::App* info = app.add_subcommand("info", "Describe a .scv file (and its residency under a transfer function), or "
                                               "any input convert reads: what it would convert to");
  info->add_option("input", i->input, "Brick file, or any input convert reads (raw, NRRD, TIFF, NIfTI, Zarr, OpenVDB)")->required();
  info->add_flag("--json", i->json, "JSON output");
  info->add_option("--tf", i->tf, "Transfer function: bricks and bytes that would be resident");
  info->callback([i] { run_info(*i); });

}

}  // namespace sparsecast::app
