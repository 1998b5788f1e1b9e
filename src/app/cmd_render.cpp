#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>

#include "app/cli_common.hpp"
#include "core/atomic_file.hpp"
#include "core/error.hpp"
#include "core/image.hpp"
#include "io/raw_volume.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

struct RenderOptions {
  std::string input, output, dims, type, spacing, range, tf, size = "512x512", view;
  std::string eye, at, up, ert = "on", stats, device = "auto";
  double fov = 30.0, sampling = 1.0, ert_threshold = 0.99, ortho_height = 0.0;
  bool ortho = false;
  unsigned frames = 0;
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

Camera build_camera(const RenderOptions& o, const VolumeInfo& info, const RenderSettings& s) {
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
  } else if (length(cross(normalize(cam.at - cam.eye), cam.up)) < 1e-3) {
    cam.up = {0, 0, 1};  // the default up happens to be parallel to the chosen view direction
  }
  cam.fov_deg = o.fov;
  cam.ortho = o.ortho;
  if (o.ortho) cam.ortho_height = o.ortho_height > 0 ? o.ortho_height : length(extent);
  return cam;
}

void run_render(const RenderOptions& o) {
  // Everything that can be checked without the volume or the device is checked first, so that
  // a typo fails in milliseconds.
  RenderSettings settings;
  parse_image_size(o.size, settings.width, settings.height);
  settings.sampling = o.sampling;
  settings.ert_threshold = o.ert_threshold;
  if (o.ert != "on" && o.ert != "off") throw Error("--ert must be on or off");
  settings.early_ray_termination = o.ert == "on";
  validate(settings);
  if (!std::isfinite(o.fov)) throw Error("--fov must be finite");
  if (!std::isfinite(o.ortho_height) || o.ortho_height < 0)
    throw Error("--ortho-height must be a positive number");
  const auto device = gpu::parse_device_preference(o.device);
  for (const std::string* path : {&o.output, &o.stats}) {
    if (path->empty()) continue;
    const auto parent = std::filesystem::absolute(*path).parent_path();
    if (!std::filesystem::is_directory(parent))
      throw Error("cannot write '" + *path + "': directory '" + parent.string() + "' does not exist");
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
  const DenseVolume volume = read_raw_volume(o.input, raw, &replaced);
  if (replaced)
    std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", replaced);
  double lo, hi;
  if (!o.range.empty()) {
    parse_range(o.range, lo, hi);
  } else {
    std::tie(lo, hi) = value_range(volume);
  }
  if (!tf) tf = TransferFunction::ramp(lo + 0.25 * (hi - lo), hi > lo ? hi : lo + 1.0);
  const Camera camera = build_camera(o, volume.info, settings);
  const ViewRays rays = make_view_rays(camera, volume.info.spacing, settings.width, settings.height);
  const ValueMapping mapping = make_value_mapping(volume.info.type, lo, hi, shader::kLutSize);

  gpu::ContextOptions context_options;
  context_options.device = device;
  gpu::Context context(context_options);
  VolumeRenderer renderer(context);
  renderer.upload_volume(volume);
  renderer.set_lut(build_lut(*tf, mapping, shader::kLutSize));
  const ImageRGBA image = renderer.render(rays, mapping, settings);
  if (!o.output.empty()) write_png(image, o.output);

  const unsigned frames = o.stats.empty() ? o.frames : std::max(o.frames, 1u);
  if (frames == 0) {
    if (!o.output.empty()) std::printf("wrote %s (%ux%u)\n", o.output.c_str(), settings.width, settings.height);
    return;
  }
  const std::vector<double> ms = renderer.time_frames(rays, mapping, settings, frames);
  const uint64_t samples = renderer.count_samples(rays, mapping, settings);
  const double med = median(ms), min = *std::min_element(ms.begin(), ms.end());
  std::printf("%s%s%ux%u, %u frames: median %.2f ms, min %.2f ms; %llu samples/frame, %.1f Msamples/s\n",
              o.output.empty() ? "" : ("wrote " + o.output + "; ").c_str(), "", settings.width,
              settings.height, frames, med, min, (unsigned long long)samples,
              med > 0 ? samples / (med * 1e3) : 0.0);
  if (!o.stats.empty()) {
    nlohmann::json stats = {
        {"device", context.device_name()},
        {"width", settings.width},
        {"height", settings.height},
        {"frames", frames},
        {"frame_ms_median", med},
        {"frame_ms_min", min},
        {"frame_ms", ms},
        {"samples_per_frame", samples},
        {"samples_per_second", med > 0 ? samples / (med * 1e-3) : 0.0},
        {"sampling", settings.sampling},
        {"ert", settings.early_ray_termination},
        {"volume", {{"path", o.input},
                    {"dims", volume.info.dims},
                    {"type", voxel_type_name(volume.info.type)},
                    {"value_range", {lo, hi}}}},
    };
    const std::string text = stats.dump(2) + "\n";
    AtomicFile out(o.stats);
    out.write(text.data(), text.size());
    out.commit();
  }
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto o = std::make_shared<RenderOptions>();
  CLI::App* cmd = app.add_subcommand("render", "Ray-cast a volume to a PNG");
  cmd->add_option("input", o->input, "Volume: raw file (dims/type from --dims/--type or the name)")->required();
  cmd->add_option("-o,--output", o->output, "Output PNG");
  cmd->add_option("--dims", o->dims, "Raw dimensions WxHxD");
  cmd->add_option("--type", o->type, "Raw voxel type: uint8, uint16, int16, float32");
  cmd->add_option("--spacing", o->spacing, "Voxel spacing X,Y,Z (default 1,1,1)");
  cmd->add_option("--range", o->range, "Value range LO:HI that the transfer-function table covers (default: data min:max)");
  cmd->add_option("--tf", o->tf, "Transfer function: JSON file {\"points\": [[v,r,g,b,a],...]} or ramp:LO:HI");
  cmd->add_option("--size", o->size, "Image size WxH")->capture_default_str();
  cmd->add_option("--view", o->view, "Axis-aligned orthographic view fitting the volume: +x -x +y -y +z -z");
  cmd->add_option("--eye", o->eye, "Camera position X,Y,Z (world units: voxels times spacing)");
  cmd->add_option("--at", o->at, "Camera target X,Y,Z (default: volume centre)");
  cmd->add_option("--up", o->up, "Camera up vector X,Y,Z (default 0,-1,0)");
  cmd->add_option("--fov", o->fov, "Vertical field of view in degrees (perspective)")->capture_default_str();
  cmd->add_flag("--ortho", o->ortho, "Orthographic projection");
  cmd->add_option("--ortho-height", o->ortho_height, "World height of the orthographic view (default: volume diagonal)");
  cmd->add_option("--sampling", o->sampling, "Sampling factor f of Eqn 2 (samples per voxel along the major axis)")->capture_default_str();
  cmd->add_option("--ert", o->ert, "Early ray termination: on|off")->capture_default_str();
  cmd->add_option("--ert-threshold", o->ert_threshold, "Opacity at which rays stop")->capture_default_str();
  cmd->add_option("--frames", o->frames, "Time N frames after a warm-up (GPU timestamps)");
  cmd->add_option("--stats", o->stats, "Write statistics JSON");
  cmd->add_option("--device", o->device, "Vulkan device: auto|lavapipe|gpu (env SPARSECAST_DEVICE)")->capture_default_str();
  cmd->callback([o] { run_render(*o); });
}

}  // namespace sparsecast::app
