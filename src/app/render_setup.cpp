#include "app/render_setup.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "app/cli_common.hpp"
#include "app/scene_file.hpp"
#include "core/atomic_file.hpp"
#include "core/block_grid.hpp"
#include "core/error.hpp"
#include "core/json_input.hpp"
#include "io/raw_volume.hpp"
#include "io/scv_reader.hpp"
#include "shared_types.h"

namespace sparsecast::app {

void add_scene_options(CLI::App& cmd, SceneOptions& o) {
  o.cli = &cmd;
  cmd.add_option("input", o.input, "Volume: .scv brick file, or raw (dims/type from --dims/--type or the name)");
  cmd.add_option("--scene", o.scene, "Scene file (JSON, docs/scenes.md); options given here override it");
  cmd.add_option("--dims", o.dims, "Raw dimensions WxHxD");
  cmd.add_option("--type", o.type, "Raw voxel type: uint8, uint16, int16, float32");
  cmd.add_option("--spacing", o.spacing, "Voxel spacing X,Y,Z (default 1,1,1)");
  cmd.add_option("--range", o.range, "Value range LO:HI that the transfer-function table covers (default: data min:max)");
  cmd.add_option("--tf", o.tf, "Transfer function: JSON file {\"points\": [[v,r,g,b,a],...]} or ramp:LO:HI");
  cmd.add_option("--size", o.size, "Image size WxH")->capture_default_str();
  cmd.add_option("--view", o.view, "Axis-aligned orthographic view fitting the volume: +x -x +y -y +z -z");
  cmd.add_option("--eye", o.eye, "Camera position X,Y,Z (world units: voxels times spacing)");
  cmd.add_option("--at", o.at, "Camera target X,Y,Z (default: volume centre)");
  cmd.add_option("--up", o.up, "Camera up vector X,Y,Z (default 0,-1,0)");
  cmd.add_option("--fov", o.fov, "Vertical field of view in degrees (perspective)")->capture_default_str();
  cmd.add_flag("--ortho", o.ortho, "Orthographic projection");
  cmd.add_option("--ortho-height", o.ortho_height, "World height of the orthographic view (default: volume diagonal)");
  cmd.add_option("--sampling", o.sampling, "Sampling factor f of Eqn 2 (samples per voxel along the major axis)")->capture_default_str();
  cmd.add_option("--ert", o.ert, "Early ray termination: on|off")->capture_default_str();
  cmd.add_option("--ert-threshold", o.ert_threshold, "Opacity at which rays stop")->capture_default_str();
  cmd.add_option("--ess", o.ess,
                 "Empty-space skipping: auto|none|block|chebyshev|anisotropic (auto: anisotropic for a volume in memory "
                 "on a CPU device, chebyshev otherwise)")
      ->capture_default_str();
  cmd.add_option("--filter", o.filter,
                 "Volume interpolation: exact (trilinear in float, as the CPU oracle), linear (the device's "
                 "filtering, faster, RMSE within 1/255 on the sweep volumes) or auto (linear where the device "
                 "filters the volume's format)")
      ->capture_default_str();
  cmd.add_option("--cells", o.cells,
                 "Cell skipping: samples in trilinear cells the transfer function makes transparent are not "
                 "fetched (same image; a copy of the voxels and about 1.5 bytes per voxel on the host, 2 bits "
                 "on the device): auto (on a CPU device, for dense integer volumes up to 256 MiB with --block 4, "
                 "per table where at most 3/4 of the occupied blocks' cells are visible), on or off")
      ->capture_default_str();
  cmd.add_option("--block", o.block,
                 "Block size B of the occupancy/distance maps: 1, 2, 4, 8 or 16 (default: for volumes in memory 1 on a "
                 "CPU device where the map has at most 16 M blocks and 512 along z, else 2 or 4, and 4 on GPUs; "
                 "for streamed brick files the smallest of 4, 8, 16 whose maps and block ranges take at most 5 % of the "
                 "budget)");
  cmd.add_option("--device", o.device, "Vulkan device: auto|lavapipe|gpu (env SPARSECAST_DEVICE)")->capture_default_str();
  cmd.add_option("--residency", o.residency,
                 "Brick files: sparse (only bricks the transfer function needs are bound), dense, or auto "
                 "(sparse where the device can)")->capture_default_str();
  cmd.add_option("--budget", o.budget, "Sparse residency memory budget, e.g. 512M, 2G (default: half the device heap)");
  cmd.add_option("--max-image-bytes", o.max_image_bytes,
                 "Largest sparse image, e.g. 2G (default: the device's sparse address space, at most 2 GiB)");
  cmd.add_option("--shading", o.shading, "Blinn-Phong shading from the gradient: on|off (default off, or the scene's)");
  cmd.add_option("--gradient-opacity", o.gradient_opacity,
                 "Opacity times a function of gradient magnitude: M:F,M:F,... (data units per world unit : factor) or off");
  cmd.add_option("--jitter", o.jitter, "Jittered ray starts: on|off, or a seed (an integer)");
  cmd.add_option("--tf2d", o.tf2d,
                 "2D transfer function (value x gradient magnitude): JSON file {\"rows\": [{\"gradient\": G, "
                 "\"points\": [[v,r,g,b,a],...]}, ...]}, or off");
}

uint64_t parse_byte_size(const std::string& text, const std::string& option) {
  size_t used = 0;
  double value = 0;
  try {
    value = std::stod(text, &used);
  } catch (...) {
    throw Error(option + " must be a size like 512M or 2G (got '" + text + "')");
  }
  std::string unit = text.substr(used);
  for (char& c : unit) c = char(std::toupper(static_cast<unsigned char>(c)));
  double scale = 1;
  if (unit == "" || unit == "B") scale = 1;
  else if (unit == "K" || unit == "KB" || unit == "KIB") scale = 1024.0;
  else if (unit == "M" || unit == "MB" || unit == "MIB") scale = 1024.0 * 1024;
  else if (unit == "G" || unit == "GB" || unit == "GIB") scale = 1024.0 * 1024 * 1024;
  else if (unit == "T" || unit == "TB" || unit == "TIB") scale = 1024.0 * 1024 * 1024 * 1024;
  else throw Error(option + " has an unknown unit '" + text.substr(used) + "' (use K, M, G or T)");
  if (!(value > 0) || !std::isfinite(value) || value * scale > 1e18)
    throw Error(option + " must be a positive size (got '" + text + "')");
  // Fractions mean what they say (0.5G is 512 MiB, rounded down to a byte); a size under one
  // byte would round to 0, which elsewhere means "the default": refused.
  if (value * scale < 1) throw Error(option + " must be at least one byte (got '" + text + "')");
  return uint64_t(value * scale);
}

nlohmann::json host_memory_json() {
  // /proc/self/status: VmHWM is peak RSS. On lavapipe the sparse page pool is shared memory,
  // which RSS counts only where a mapping has touched it (our mapping's entries are dropped after
  // each upload; the images' as the shader reads), so the pool's size is reported beside it.
  nlohmann::json j = nlohmann::json::object();
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return j;
  char line[256];
  while (std::fgets(line, sizeof line, f)) {
    char key[64];
    unsigned long long kib = 0;
    if (std::sscanf(line, "%63[^:]: %llu kB", key, &kib) == 2) {
      const std::string k = key;
      if (k == "VmHWM" || k == "VmRSS" || k == "RssAnon" || k == "RssFile" || k == "RssShmem") j[k + "_bytes"] = kib * 1024;
    }
  }
  std::fclose(f);
  // Memory mappings: lavapipe maps every bound sparse page on its own, and the kernel allows
  // vm.max_map_count of them (65530 by default) per process.
  if (const uint64_t n = gpu::process_memory_mappings()) j["memory_mappings"] = n;
  return j;
}

nlohmann::json residency_json(const Scene& scene, const SceneRenderer& gpu) {
  if (!gpu.renderer.sparse())
    return {{"residency", "dense"}, {"residency_note", gpu.residency_note}, {"bytes_dense", scene.info.byte_size()}};
  const double upload_s = gpu.upload.upload_ms * 1e-3, bind_s = gpu.upload.bind_ms * 1e-3;
  return {{"residency", "sparse"},
          {"residency_note", gpu.residency_note},
          {"level", gpu.level},
          {"volume_images", gpu.volume_images},
          {"coarse_level", gpu.renderer.multires() ? nlohmann::json(gpu.coarse_level) : nlohmann::json(nullptr)},
          {"coarse_bricks_resident", gpu.coarse_bricks_resident},
          {"blocks_drawn_coarser", gpu.renderer.multires() ? std::count(gpu.renderer.lod_map().begin(),
                                                                          gpu.renderer.lod_map().end(), uint8_t(1))
                                                             : 0},
          {"bricks_total", gpu.plan.needed.size()},
          {"bricks_occupied", gpu.plan.bricks_needed},
          {"bricks_resident", gpu.plan.bricks_resident},
          {"bricks_missing", gpu.plan.bricks_missing},
          {"bricks_failed", gpu.upload.bricks_failed},
          {"blocks_uncovered", gpu.renderer.uncovered_blocks()},
          {"bytes_dense", gpu.bytes_dense},
          {"bytes_resident", gpu.renderer.resident_bytes()},
          {"budget_bytes", gpu.plan.budget_bytes},
          {"overhead_bytes", gpu.overhead_bytes},
          {"upload_mb_per_s", upload_s > 0 ? gpu.upload.bytes_uploaded / 1e6 / upload_s : 0.0},
          {"binds_per_s", bind_s > 0 ? gpu.upload.bricks_bound / bind_s : 0.0},
          {"upload_ms", gpu.upload.upload_ms},
          {"page_pool_bytes", gpu.renderer.pool_bytes()},
          {"upload_path", gpu.upload.direct ? "direct to mapped sparse memory (verified at start-up)"
                                            : "vkCmdCopyBufferToImage"},
          {"bind_ms", gpu.upload.bind_ms}};
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

void write_text_file(const std::string& path, const std::string& text) {
  AtomicFile out(path);
  out.write(text.data(), text.size());
  out.commit();
}

namespace {

Camera build_camera(const SceneOptions& o, const VolumeInfo& info, const RenderSettings& s) {
  const Vec3 extent = info.extent();
  const bool explicit_camera = !o.eye.empty() || !o.at.empty() || !o.up.empty();
  if (!o.view.empty()) {
    if (explicit_camera) throw Error("--view cannot be combined with --eye/--at/--up");
    return axis_view(o.view, extent, s.width, s.height);
  }
  Camera cam = default_view(extent);
  if (!o.eye.empty()) cam.eye = parse_vec3(o.eye, "--eye");
  if (!o.at.empty()) cam.at = parse_vec3(o.at, "--at");
  if (!o.up.empty()) {
    cam.up = parse_vec3(o.up, "--up");
  } else if (length(cam.at - cam.eye) > 0 &&
             length(cross(normalize(cam.at - cam.eye), cam.up)) < 1e-3) {
    cam.up = {0, 0, 1};  // the default up happens to be parallel to the chosen view direction
  }
  cam.fov_deg = o.fov;
  cam.ortho = o.ortho;
  if (o.ortho) cam.ortho_height = o.ortho_height > 0 ? o.ortho_height : length(extent);
  return cam;
}

}  // namespace

namespace {
bool on_off(const std::string& value, const char* option) {
  if (value == "on") return true;
  if (value == "off") return false;
  throw Error(std::string(option) + " must be on or off (got '" + value + "')");
}

// The scene's effects with the command line's overrides.
Effects effects_from_options(const SceneOptions& o) {
  Effects e = o.effects;
  if (!o.shading.empty()) e.shading = on_off(o.shading, "--shading");
  if (!o.jitter.empty()) {
    if (o.jitter == "on" || o.jitter == "off") {
      e.jitter = o.jitter == "on";
    } else {
      size_t used = 0;
      unsigned long seed = 0;
      try {
        seed = std::stoul(o.jitter, &used);
      } catch (...) {
        used = 0;
      }
      if (used != o.jitter.size() || seed > 0xffffffffu) throw Error("--jitter must be on, off or a seed in [0, 2^32)");
      e.jitter = true;
      e.jitter_seed = uint32_t(seed);
    }
  }
  if (!o.gradient_opacity.empty()) {
    e.gradient_points.clear();
    e.gradient_opacity = o.gradient_opacity != "off";
    if (e.gradient_opacity) {
      std::stringstream list(o.gradient_opacity);
      std::string item;
      while (std::getline(list, item, ',')) {
        double m = 0, f = 0;
        char colon = 0, extra = 0;
        if (std::sscanf(item.c_str(), "%lf %c %lf %c", &m, &colon, &f, &extra) != 3 || colon != ':')
          throw Error("--gradient-opacity must be M:F,M:F,... or off (got '" + item + "')");
        e.gradient_points.push_back({m, f});
      }
    }
  }
  if (!o.tf2d.empty()) {
    e.transfer_2d = false;
    if (o.tf2d != "off") {
      const nlohmann::json doc = parse_json(read_json_file(o.tf2d, "2D transfer function file"),
                                            "2D transfer function '" + o.tf2d + "'");
      parse_transfer_2d_json(doc, "2D transfer function '" + o.tf2d + "'", e);
    }
  }
  validate(e);
  return e;
}
}  // namespace

Scene load_scene(const SceneOptions& cli_options, const std::vector<std::string>& outputs) {
  const SceneOptions o = merge_scene_file(cli_options);
  if (o.input.empty()) throw Error("no volume: give INPUT, or --scene with volume.path");
  Scene scene;
  scene.input = o.input;
  scene.dims_text = o.dims, scene.type_text = o.type, scene.spacing_text = o.spacing;
  scene.residency_text = o.residency, scene.device_text = o.device;
  RenderSettings& settings = scene.settings;
  parse_image_size(o.size, settings.width, settings.height);
  settings.sampling = o.sampling;
  settings.ert_threshold = o.ert_threshold;
  if (o.ert != "on" && o.ert != "off") throw Error("--ert must be on or off");
  settings.early_ray_termination = o.ert == "on";
  scene.ess_auto = o.ess == "auto";
  settings.ess = scene.ess_auto ? EssMode::Chebyshev : parse_ess_mode(o.ess);  // auto: SceneRenderer decides
  scene.filter_auto = o.filter == "auto";
  if (o.cells != "auto" && o.cells != "on" && o.cells != "off") throw Error("--cells must be auto, on or off");
  scene.cells = o.cells;
  settings.filter = scene.filter_auto ? Filter::Exact : parse_filter(o.filter);
  settings.effects = effects_from_options(o);
  validate(settings);
  scene.block_auto = o.block == 0;
  scene.block = o.block ? o.block : 4;
  make_block_grid({1, 1, 1}, scene.block);  // validates the block size
  if (!std::isfinite(o.fov)) throw Error("--fov must be finite");
  if (!std::isfinite(o.ortho_height) || o.ortho_height < 0)
    throw Error("--ortho-height must be a positive number");
  scene.device = gpu::parse_device_preference(o.device);
  // What each output gets (temporary + rename, or streamed), before any work; never the input.
  check_outputs(outputs, {.inputs = {o.input, o.scene}});
  std::optional<TransferFunction> tf;
  if (!o.tf.empty()) tf = TransferFunction::parse_option(o.tf);
  else if (!o.tf_json.empty()) tf = TransferFunction::from_json_text(o.tf_json, "in scene " + o.scene);
  RawReadOptions raw;
  if (!o.dims.empty()) raw.dims = parse_dims(o.dims);
  if (!o.type.empty()) raw.type = parse_voxel_type(o.type);
  if (!o.spacing.empty()) {
    raw.spacing = parse_vec3(o.spacing, "--spacing");
    if (!(raw.spacing.x > 0 && raw.spacing.y > 0 && raw.spacing.z > 0))
      throw Error("--spacing must be positive");
  }

  if (o.residency != "auto" && o.residency != "sparse" && o.residency != "dense")
    throw Error("--residency must be auto, sparse or dense");
  if (!o.budget.empty()) scene.budget_bytes = parse_byte_size(o.budget, "--budget");
  if (!o.max_image_bytes.empty()) scene.max_image_bytes = parse_byte_size(o.max_image_bytes, "--max-image-bytes");

  size_t replaced = 0;
  if (ScvReader::is_scv(o.input)) {
    if (!o.dims.empty() || !o.type.empty()) throw Error("--dims and --type apply to raw input only");
    scene.reader = std::make_shared<ScvReader>(o.input);
    const auto& h = scene.reader->header();
    scene.info.dims = h.dims;
    scene.info.type = h.type;
    scene.info.spacing = o.spacing.empty() ? h.spacing : raw.spacing;
    // auto: sparse when skipping is on (without a skip map every voxel is read); SceneRenderer
    // falls back to dense, saying so, on a device without sparse residency.
    scene.sparse = o.residency == "sparse" || (o.residency == "auto" && settings.ess != EssMode::None);
    scene.sparse_required = o.residency == "sparse";
    if (scene.sparse && scene.budget_bytes) {  // before the device starts: a budget too small for the maps
      // The smallest maps: a chosen block size, or 16 (what plan_stream falls back to).
      const unsigned block = scene.block_auto ? 16 : scene.block;
      const uint64_t overhead = VolumeRenderer::overhead_bytes(h.dims, block, false, h.dims, block, 4,
                                                               settings.ess == EssMode::Anisotropic);
      if (scene.budget_bytes <= overhead)
        throw Error("--budget " + std::to_string(scene.budget_bytes >> 10) + " KiB does not even hold the occupancy and "
                    "distance maps and block ranges (" + std::to_string(overhead >> 10) + " KiB at --block " +
                    std::to_string(block) + (block < 16 ? "; a larger --block makes them smaller)" : ")"));
    }
    if (!scene.sparse) {
      scene.volume = scene.reader->read_level(0);
      scene.volume.info.spacing = scene.info.spacing;
      replaced = replace_non_finite(scene.volume);
    }
  } else {
    if (o.residency == "sparse") throw Error("--residency sparse needs a brick file (.scv): convert the volume first");
    scene.volume = read_raw_volume(o.input, raw, &replaced);
    scene.info = scene.volume.info;
  }
  // The volume's world extent (voxels x spacing) places the default camera and bounds every ray;
  // a spacing that makes it overflow (1e308) failed later with a camera message.
  const Vec3 extent = scene.info.extent();
  if (!(extent.x <= 1e11 && extent.y <= 1e11 && extent.z <= 1e11))
    throw Error("the volume's extent (dimensions x spacing " + format_dims(scene.info.dims) + " x (" +
                std::to_string(scene.info.spacing.x) + ", " + std::to_string(scene.info.spacing.y) + ", " +
                std::to_string(scene.info.spacing.z) + ")) is larger than 1e11 world units");
  if (replaced)
    std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", replaced);
  if (!o.range.empty()) {
    parse_range(o.range, scene.lo, scene.hi);
  } else if (scene.sparse) {
    scene.lo = scene.reader->header().value_min;  // finite min/max of the file
    scene.hi = scene.reader->header().value_max;
  } else {
    std::tie(scene.lo, scene.hi) = value_range(scene.volume);
  }
  scene.tf = tf ? *tf
                : TransferFunction::ramp(scene.lo + 0.25 * (scene.hi - scene.lo),
                                         scene.hi > scene.lo ? scene.hi : scene.lo + 1.0);
  scene.camera = build_camera(o, scene.info, settings);
  scene.rays = make_view_rays(scene.camera, scene.info.spacing, settings.width, settings.height);
  scene.mapping = make_value_mapping(scene.info.type, scene.lo, scene.hi, shader::kLutSize);
  if (scene.sparse && settings.ess == EssMode::None)
    throw Error("--ess none reads every voxel, which a sparse volume does not have: use --ess block, chebyshev or anisotropic, "
                "or --residency dense");
  scene.lut = build_lut(scene.tf, scene.mapping, shader::kLutSize);
  if (settings.effects.transfer_2d) {
    // The 2D function replaces the 1D one; its envelope (the rows' maximum) is the 1D table that
    // decides visibility: occupancy, needed bricks and the shader's first test.
    if (tf) throw Error("a 2D transfer function replaces --tf / transfer_function: give one of them");
    scene.lut = transfer_2d_envelope(build_transfer_2d_lut(settings.effects, scene.mapping, shader::kLutSize),
                                     settings.effects.transfer_2d_rows.size(), shader::kLutSize);
  }
  return scene;
}

}  // namespace sparsecast::app
