#include "app/render_setup.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "app/cli_common.hpp"
#include "core/atomic_file.hpp"
#include "core/block_grid.hpp"
#include "core/error.hpp"
#include "io/raw_volume.hpp"
#include "io/scv_reader.hpp"
#include "shared_types.h"

namespace sparsecast::app {

void add_scene_options(CLI::App& cmd, SceneOptions& o) {
  cmd.add_option("input", o.input, "Volume: .scv brick file, or raw (dims/type from --dims/--type or the name)")->required();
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
  cmd.add_option("--ess", o.ess, "Empty-space skipping: none|block|chebyshev")->capture_default_str();
  cmd.add_option("--block", o.block, "Block size B of the occupancy/distance maps: 4, 8 or 16")->capture_default_str();
  cmd.add_option("--resume", o.resume, "Transparent run (voxels) after which skipping resumes (default 1.5 B)");
  cmd.add_option("--device", o.device, "Vulkan device: auto|lavapipe|gpu (env SPARSECAST_DEVICE)")->capture_default_str();
}

namespace {
gpu::ContextOptions context_options_for(const Scene& scene) {
  gpu::ContextOptions options;
  options.device = scene.device;
  return options;
}
}  // namespace

SceneRenderer::SceneRenderer(const Scene& scene) : context(context_options_for(scene)), renderer(context) {
  renderer.upload_volume(scene.volume, scene.mapping, scene.block);
  maps = renderer.set_lut(scene.lut);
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

Scene load_scene(const SceneOptions& o, const std::vector<std::string>& outputs) {
  Scene scene;
  RenderSettings& settings = scene.settings;
  parse_image_size(o.size, settings.width, settings.height);
  settings.sampling = o.sampling;
  settings.ert_threshold = o.ert_threshold;
  if (o.ert != "on" && o.ert != "off") throw Error("--ert must be on or off");
  settings.early_ray_termination = o.ert == "on";
  settings.ess = parse_ess_mode(o.ess);
  settings.resume_voxels = o.resume;
  if (o.resume < 0) throw Error("--resume must be positive");
  validate(settings);
  make_block_grid({1, 1, 1}, o.block);  // validates the block size
  scene.block = o.block;
  if (!std::isfinite(o.fov)) throw Error("--fov must be finite");
  if (!std::isfinite(o.ortho_height) || o.ortho_height < 0)
    throw Error("--ortho-height must be a positive number");
  scene.device = gpu::parse_device_preference(o.device);
  for (const std::string& path : outputs) {
    if (path.empty()) continue;
    const auto parent = std::filesystem::absolute(path).parent_path();
    if (!std::filesystem::is_directory(parent))
      throw Error("cannot write '" + path + "': directory '" + parent.string() + "' does not exist");
  }
  std::optional<TransferFunction> tf;
  if (!o.tf.empty()) tf = TransferFunction::parse_option(o.tf);
  RawReadOptions raw;
  if (!o.dims.empty()) raw.dims = parse_dims(o.dims);
  if (!o.type.empty()) raw.type = parse_voxel_type(o.type);
  if (!o.spacing.empty()) {
    raw.spacing = parse_vec3(o.spacing, "--spacing");
    if (!(raw.spacing.x > 0 && raw.spacing.y > 0 && raw.spacing.z > 0))
      throw Error("--spacing must be positive");
  }

  size_t replaced = 0;
  if (ScvReader::is_scv(o.input)) {
    if (!o.dims.empty() || !o.type.empty()) throw Error("--dims and --type apply to raw input only");
    const ScvReader reader(o.input);
    scene.volume = reader.read_level(0);
    if (!o.spacing.empty()) scene.volume.info.spacing = raw.spacing;
    replaced = replace_non_finite(scene.volume);
  } else {
    scene.volume = read_raw_volume(o.input, raw, &replaced);
  }
  if (replaced)
    std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", replaced);
  if (!o.range.empty()) {
    parse_range(o.range, scene.lo, scene.hi);
  } else {
    std::tie(scene.lo, scene.hi) = value_range(scene.volume);
  }
  scene.tf = tf ? *tf
                : TransferFunction::ramp(scene.lo + 0.25 * (scene.hi - scene.lo),
                                         scene.hi > scene.lo ? scene.hi : scene.lo + 1.0);
  scene.camera = build_camera(o, scene.volume.info, settings);
  scene.rays = make_view_rays(scene.camera, scene.volume.info.spacing, settings.width, settings.height);
  scene.mapping = make_value_mapping(scene.volume.info.type, scene.lo, scene.hi, shader::kLutSize);
  scene.lut = build_lut(scene.tf, scene.mapping, shader::kLutSize);
  return scene;
}

}  // namespace sparsecast::app
