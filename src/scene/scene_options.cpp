#include "scene/scene_options.hpp"

#include "util/error.hpp"
#include "util/json_input.hpp"

namespace sparsecast {
namespace {

// An option whose text `parse` turns into its typed field once, as CLI11 reads it.
template <class Parse>
CLI::Option* typed(CLI::App& cmd, const std::string& name, const std::string& help, Parse parse) {
  return cmd.add_option_function<std::string>(name, [parse](const std::string& text) { parse(text); }, help);
}

template <class T>
AutoOr<T> auto_or(const std::string& text, T (*parse)(const std::string&)) {
  return text == "auto" ? AutoOr<T>{} : AutoOr<T>{parse(text)};
}

}  // namespace

SceneDesc SceneArgs::desc(const SceneDesc& defaults) const {
  const SceneDesc file = scene_file.empty() ? SceneDesc{} : read_scene_file(scene_file);
  SceneDesc d = merge(cli, merge(file, defaults));
  validate(d);
  return d;
}

void add_scene_options(CLI::App& cmd, SceneArgs& a, const char* size_default) {
  SceneDesc& d = a.cli;
  cmd.add_option_function<std::string>(
      "input", [&d](const std::string& path) { d.volume.path = path; },
      "Volume: .scv brick file, or raw (dims/type from --dims/--type or the name)");
  cmd.add_option("--scene", a.scene_file, "Scene file (JSON, docs/scenes.md); options given here override it");
  typed(cmd, "--dims", "Raw dimensions WxHxD", [&d](const std::string& s) { d.volume.dims = parse_dims(s); });
  typed(cmd, "--type", "Raw voxel type: uint8, uint16, int16, float32",
        [&d](const std::string& s) { d.volume.type = parse_voxel_type(s); });
  typed(cmd, "--spacing", "Voxel spacing X,Y,Z (default 1,1,1)",
        [&d](const std::string& s) { d.volume.spacing = parse_vec3(s, "--spacing"); });
  typed(cmd, "--range", "Value range LO:HI that the transfer-function table covers (default: data min:max)",
        [&d](const std::string& s) { d.volume.range = parse_range(s, "--range"); });
  typed(cmd, "--tf", "Transfer function: JSON file {\"points\": [[v,r,g,b,a],...]} or ramp:LO:HI",
        [&d](const std::string& s) { d.tf = TransferFunction::parse_option(s); });
  typed(cmd, "--size", std::string("Image size WxH (default ") + size_default + ")", [&d](const std::string& s) {
    const auto [w, h] = parse_image_size(s, "--size");
    d.width = w, d.height = h;
  });
  typed(cmd, "--view", "Axis-aligned orthographic view fitting the volume: +x -x +y -y +z -z",
        [&d](const std::string& s) { d.camera.view = parse_axis_view(s, "--view"); });
  typed(cmd, "--eye", "Camera position X,Y,Z (world units: voxels times spacing)",
        [&d](const std::string& s) { d.camera.eye = parse_vec3(s, "--eye"); });
  typed(cmd, "--at", "Camera target X,Y,Z (default: volume centre)",
        [&d](const std::string& s) { d.camera.at = parse_vec3(s, "--at"); });
  typed(cmd, "--up", "Camera up vector X,Y,Z (default 0,-1,0)",
        [&d](const std::string& s) { d.camera.up = parse_vec3(s, "--up"); });
  cmd.add_option_function<double>("--fov", [&d](double v) { d.camera.fov = v; },
                                  "Vertical field of view in degrees (perspective; default 30)");
  cmd.add_flag_callback("--ortho", [&d] { d.camera.ortho = true; }, "Orthographic projection");
  cmd.add_option_function<double>("--ortho-height", [&d](double v) { d.camera.ortho_height = v; },
                                  "World height of the orthographic view (default: volume diagonal)");
  cmd.add_option_function<double>("--sampling", [&d](double v) { d.quality.sampling = v; },
                                  "Sampling factor f of Eqn 2 (samples per voxel along the major axis; default 1)");
  typed(cmd, "--ert", "Early ray termination: on|off (default on)",
        [&d](const std::string& s) { d.quality.ert = parse_on_off(s, "--ert"); });
  typed(cmd, "--opacity-correction",
        "Opacity correction for the step length: exact (per sample, as the CPU oracle; default) or table (a "
        "quality mode, composite only: the table corrected once for the view's nominal step, as VTK does; "
        "faster on dense volumes; sparsecast sweep's \"opacity\" rows give its error)",
        [&d](const std::string& s) { d.quality.opacity_table = parse_opacity_correction(s, "--opacity-correction"); });
  cmd.add_option_function<double>("--ert-threshold", [&d](double v) { d.quality.ert_threshold = v; },
                                  "Opacity at which rays stop (default 0.99)");
  typed(cmd, "--blend",
        "How samples combine along a ray: composite (emission-absorption, the default), mip (the sample of "
        "largest table opacity: with a ramp, the maximum intensity projection), minip, average, additive (emission "
        "summed) or iso:VALUE (the shaded surface where the data first reaches VALUE); docs/usage.md",
        [&d](const std::string& s) { d.blend = parse_blend(s); });
  add_channel_options(cmd, d.channels);
  typed(cmd, "--clip",
        "Clip box X0:X1,Y0:Y1,Z0:Z1 in world units (voxels times spacing, as --eye): rays sample only inside it "
        "(and inside the scene's clip planes); docs/usage.md",
        [&d](const std::string& s) { d.clip.box = parse_clip_box(s, "--clip"); });
  typed(cmd, "--ess",
        "Empty-space skipping: auto|none|block|chebyshev|anisotropic (default auto: anisotropic for a volume in "
        "memory on a CPU device, chebyshev otherwise)",
        [&d](const std::string& s) { d.quality.ess = auto_or<EssMode>(s, parse_ess_mode); });
  typed(cmd, "--filter",
        "Volume interpolation: exact (trilinear in float, as the CPU oracle; on a CPU device a volume in memory "
        "keeps a copy of 4x its bytes, up to 1 GiB, that makes it about as fast as linear, faster on dense "
        "volumes), linear (the device's filtering, RMSE within 1/255 on the sweep volumes) or auto (default: "
        "linear where the device filters the volume's format)",
        [&d](const std::string& s) { d.quality.filter = auto_or<Filter>(s, parse_filter); });
  typed(cmd, "--cells",
        "Cell skipping: samples in trilinear cells the transfer function makes transparent are not fetched (same "
        "image; a copy of the voxels and about 1.5 bytes per voxel on the host, 2 bits on the device): auto "
        "(default; on a CPU device, for dense integer volumes up to 256 MiB with --block 4, per table where at most "
        "3/4 of the occupied blocks' cells are visible), on or off",
        [&d](const std::string& s) { d.quality.cells = parse_cells(s, "--cells"); });
  cmd.add_option_function<unsigned>(
      "--block", [&d](unsigned b) { d.quality.block = b; },
      "Block size B of the occupancy/distance maps: 1, 2, 4, 8 or 16 (default: for volumes in memory 1 on a CPU "
      "device where the map has at most 16 M blocks and 512 along z, else 2 or 4, and 4 on GPUs; for streamed "
      "brick files the smallest of 4, 8, 16 whose maps and block ranges take at most 5 % of the budget)");
  typed(cmd, "--device", "Vulkan device: auto|lavapipe|gpu (default auto; env SPARSECAST_DEVICE)",
        [&d](const std::string& s) { d.device = gpu::parse_device_preference(s); });
  typed(cmd, "--residency",
        "Brick files: sparse (only bricks the transfer function needs are bound), dense, or auto (default: sparse "
        "where the device can)",
        [&d](const std::string& s) { d.residency.mode = parse_residency(s, "--residency"); });
  typed(cmd, "--budget", "Sparse residency memory budget, e.g. 512M, 2G (default: half the device heap)",
        [&d](const std::string& s) { d.residency.budget_bytes = parse_byte_size(s, "--budget"); });
  typed(cmd, "--max-image-bytes",
        "Largest sparse image, e.g. 2G (default: the device's sparse address space, at most 2 GiB)",
        [&d](const std::string& s) { d.residency.max_image_bytes = parse_byte_size(s, "--max-image-bytes"); });
  typed(cmd, "--shading", "Blinn-Phong shading from the gradient: on|off (default off, or the scene's)",
        [&d](const std::string& s) { d.effect_overrides.shading = parse_on_off(s, "--shading"); });
  typed(cmd, "--gradient-opacity",
        "Opacity times a function of gradient magnitude: M:F,M:F,... (data units per world unit : factor) or off",
        [&d](const std::string& s) { d.effect_overrides.gradient_points = parse_gradient_points(s); });
  typed(cmd, "--jitter", "Jittered ray starts: on|off, or a seed (an integer)",
        [&d](const std::string& s) { d.effect_overrides.jitter = parse_jitter(s); });
  typed(cmd, "--overlay",
        "Overlays drawn over the volume: scale-bar (a round length in the spacing's unit), axes (x red, y green, "
        "z blue), colorbar (the table, or each channel's window), comma-separated, or none (default none)",
        [&d](const std::string& s) {
          const OverlaySet o = parse_overlays(s);
          d.overlays.scale_bar = o.scale_bar, d.overlays.axes = o.axes, d.overlays.colorbar = o.colorbar;
        });
  typed(cmd, "--scale-unit", "The scale bar's unit where the input does not say it: nm, um, mm, cm, m or units",
        [&d](const std::string& s) { d.overlays.unit = parse_length_unit(s, "--scale-unit"); });
  typed(cmd, "--tf2d",
        "2D transfer function (value x gradient magnitude): JSON file {\"rows\": [{\"gradient\": G, \"points\": "
        "[[v,r,g,b,a],...]}, ...]}, or off",
        [&d](const std::string& s) {
          Effects e;
          if (s != "off") {
            const std::string where = "2D transfer function '" + s + "'";
            parse_transfer_2d_json(parse_json(read_json_file(s, "2D transfer function file"), where), where, e);
          }
          d.effect_overrides.transfer_2d = e;
        });
}

}  // namespace sparsecast
