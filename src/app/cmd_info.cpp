// `info`: what a .scv file holds (formats/scv.md), as text or JSON, with its channels and the
// residency under a transfer function.
#include <cstdio>
#include <nlohmann/json.hpp>

#include "app/cli_common.hpp"
#include "core/transfer_function.hpp"
#include "io/scv_reader.hpp"
#include "maps/block_grid.hpp"
#include "maps/residency.hpp"
#include "shared_types.h"
#include "util/error.hpp"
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
// (the file's, else its value range), value range and visibility.
nlohmann::json channel_list(const ScvReader& reader) {
  const uint32_t C = reader.channel_count();
  nlohmann::json out = nlohmann::json::array();
  for (uint32_t c = 0; c < C; ++c) {
    const ChannelDisplay& d = reader.channels()[c];
    const auto range = reader.channel_range(c);
    const Vec3 color = d.color.value_or(default_channel_color(c, C));
    const auto window = d.window.value_or(range);
    out.push_back({{"name", channel_label(d, c)},
                   {"color", {color.x, color.y, color.z}},
                   {"window", {window.first, window.second}},
                   {"range", {range.first, range.second}},
                   {"visible", d.visible}});
  }
  return out;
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
  j["channels"] = channel_list(reader);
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
  if (C > 1) {
    std::printf("%u channels:\n", C);
    for (uint32_t c = 0; c < C; ++c) {
      const nlohmann::json& ch = j["channels"][c];
      std::printf("  %u %s: color %.3g,%.3g,%.3g, window [%g, %g], values [%g, %g]%s\n", c,
                  ch["name"].get<std::string>().c_str(), ch["color"][0].get<double>(), ch["color"][1].get<double>(),
                  ch["color"][2].get<double>(), ch["window"][0].get<double>(), ch["window"][1].get<double>(),
                  ch["range"][0].get<double>(), ch["range"][1].get<double>(), ch["visible"].get<bool>() ? "" : " (hidden)");
    }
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

}  // namespace

void add_info_command(CLI::App& app) {
  auto i = std::make_shared<InfoCli>();
  CLI::App* info = app.add_subcommand("info", "Describe a .scv file (and its residency under a transfer function)");
  info->add_option("input", i->input, "Brick file")->required();
  info->add_flag("--json", i->json, "JSON output");
  info->add_option("--tf", i->tf, "Transfer function: bricks and bytes that would be resident");
  info->callback([i] { run_info(*i); });

}

}  // namespace sparsecast::app
