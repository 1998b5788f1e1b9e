// `sparsecast sweep SCENE -o PREFIX`: what accuracy costs in time (issue 6). Renders the scene
// over sampling factor, block size, filter, pyramid level and voxel precision, measures frame
// time and the error against the CPU oracle (double precision, high f), the cost of each
// effect, and whether effects that are not asked for are free; sweep_report.cpp writes
// PREFIX.md, PREFIX.json, PREFIX.svg.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "app/report.hpp"
#include "app/sweep_report.hpp"
#include "scene/choices.hpp"
#include "scene/scene_desc.hpp"
#include "util/error.hpp"
#include "util/atomic_file.hpp"
#include "core/image.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

using namespace sweep;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::vector<double> parse_list(const std::string& text, const char* option) {
  std::vector<double> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw 0;
    } catch (...) {
      throw Error(std::string(option) + " must be a comma-separated list of numbers (got '" + text + "')");
    }
  }
  if (out.empty()) throw Error(std::string(option) + " is empty");
  return out;
}

// One volume as the renderer gets it: a pyramid level or a precision of the scene's volume.
struct Variant {
  DenseVolume volume;
  ValueMapping mapping;
  double gradient_scale = 1.0;  // data units of the original -> units of this variant
};

class Sweep {
 public:
  Sweep(const Scene& scene, const SweepOptions& o) : scene_(scene), o_(o), context_(context_options()), renderer_(context_) {
    RendererOptions options = renderer_.options();
    options.skip = skip_rule(scene.settings, scene.mapping);  // the maps follow the scene's blend mode
    renderer_.set_options(options);
  }

  Measured measure(const std::string& parameter, const std::string& value, const Variant& v, unsigned block,
                   const RenderSettings& s, const ImageRGBA* reference) {
    upload(v, block);
    const ViewRays rays = rays_for(v, s);
    Measured m;
    m.parameter = parameter;
    m.value = value;
    const ImageRGBA image = renderer_.render(rays, s);
    const std::vector<double> ms = time_frames_batched(renderer_, rays, s, o_.frames);
    m.frame_ms = median(ms);
    m.frame_ms_min = *std::min_element(ms.begin(), ms.end());
    m.frame_ms_max = *std::max_element(ms.begin(), ms.end());
    const FrameCounters c = renderer_.count(rays, s);
    m.samples_per_ray = c.rays ? double(c.volume_samples) / double(c.rays) : 0.0;
    if (reference) {
      m.has_error = true;
      m.error = compare_images(image, *reference);
    }
    std::printf("  %-10s %-18s %9.2f ms  %8.1f samples/ray", parameter.c_str(), value.c_str(), m.frame_ms, m.samples_per_ray);
    if (m.has_error) std::printf("  RMSE %.2e  max %.4f  PSNR %5.1f dB  >1/255 %6.2f %%", m.error.rmse, m.error.max_abs,
                                 m.error.psnr_db, 100 * m.error.share_over_1_255);
    std::printf("\n");
    std::fflush(stdout);
    return m;
  }

  // Frame times of several pipelines (settings, and whether to use the build without effect
  // code) interleaved round by round on the same warm device, so that drift and noise hit all
  // alike: times[k] holds rounds x frames values of pipeline k.
  std::vector<std::vector<double>> interleaved(const Variant& v, unsigned block,
                                               const std::vector<std::pair<RenderSettings, bool>>& pipelines) {
    upload(v, block);
    std::vector<std::vector<double>> times(pipelines.size());
    for (unsigned r = 0; r < o_.rounds; ++r)
      for (size_t j = 0; j < pipelines.size(); ++j) {
        const size_t k = (j + r) % pipelines.size();  // rotate the order: no pipeline always runs first
        const RenderSettings& s = pipelines[k].first;
        const ViewRays rays = rays_for(v, s);
        set_without_effect_code(pipelines[k].second);
        const auto ms = time_frames_batched(renderer_, rays, s, o_.frames);
        times[k].insert(times[k].end(), ms.begin(), ms.end());
      }
    set_without_effect_code(false);
    return times;
  }

  FrameCounters count(const Variant& v, unsigned block, const RenderSettings& s) {
    upload(v, block);
    return renderer_.count(rays_for(v, s), s);
  }

  std::string device() const { return context_.device_name(); }
  bool filters_linearly(VoxelType type) const { return renderer_.filters_linearly(type); }
  bool cpu_device() const { return context_.is_cpu_device(); }

 private:
  void set_without_effect_code(bool on) {
    RendererOptions options = renderer_.options();
    options.without_effect_code = on;
    renderer_.set_options(options);
  }
  gpu::ContextOptions context_options() const {
    gpu::ContextOptions c;
    c.device = scene_.device;
    return c;
  }
  // The scene's camera in the texel space of a variant (a pyramid level has its own spacing).
  ViewRays rays_for(const Variant& v, const RenderSettings& s) const {
    return make_view_rays(scene_.camera, v.volume.info.spacing, s.width, s.height);
  }
  void upload(const Variant& v, unsigned block) {
    if (uploaded_ == &v && uploaded_block_ == block) return;
    renderer_.upload_volume(v.volume, v.mapping, block);
    renderer_.set_lut(scene_.lut);
    uploaded_ = &v;
    uploaded_block_ = block;
  }

  const Scene& scene_;
  const SweepOptions& o_;
  gpu::Context context_;
  VolumeRenderer renderer_;
  const Variant* uploaded_ = nullptr;
  unsigned uploaded_block_ = 0;
};

// Effects with gradient magnitudes given in the original data units, for a variant whose values
// are in other units.
Effects rescaled(Effects e, double gradient_scale) {
  for (auto& p : e.gradient_points) p[0] *= gradient_scale;
  return e;
}


// What every axis shares: the scene, the device, the scene's settings with the device's
// choices made, the reference image, the volumes uploaded so far and the rows measured so far.
struct Axes {
  const Scene& scene;
  const SweepOptions& o;
  Sweep& sweep;
  const RenderSettings base;
  const unsigned block;
  const ImageRGBA& reference;
  // Each variant behind its own pointer: Sweep knows the uploaded one by its address, which
  // must outlive the vector's growth.
  std::vector<std::unique_ptr<Variant>> variants;
  std::vector<Measured> rows;

  const Variant& add_variant(DenseVolume v, ValueMapping m, double gradient_scale) {
    variants.push_back(std::make_unique<Variant>(Variant{std::move(v), m, gradient_scale}));
    return *variants.back();
  }
  const Variant& native() const { return *variants.front(); }  // added first, in run_sweep
  void add_row(const std::string& parameter, const std::string& value, const Variant& v, unsigned b,
               const RenderSettings& s, bool baseline) {
    rows.push_back(sweep.measure(parameter, value, v, b, s, &reference));
    rows.back().baseline = baseline;
  }
};

void sampling_rows(Axes& a, const std::vector<double>& samplings) {
  std::printf("sampling factor f:\n");
  for (double f : samplings) {
    RenderSettings s = a.base;
    s.sampling = f;
    validate(s);
    a.add_row("sampling", number_text(f), a.native(), a.block, s, f == a.base.sampling);
  }
}

void block_rows(Axes& a) {
  std::printf("block size B (f = %g):\n", a.base.sampling);
  for (unsigned b : {1u, 2u, 4u, 8u, 16u}) a.add_row("block", std::to_string(b), a.native(), b, a.base, b == a.block);
}

// The filter rows: the product default (--filter auto) is linear where the device filters the
// format; these rows are the measurement behind that choice (RMSE within 1/255 of the oracle).
// At the scene's f and at the finest f of the sweep, where the sampling's own error is small
// and what is left is the filter's.
void filter_rows(Axes& a, double finest) {
  const RenderSettings& base = a.base;
  std::printf("filter (f = %g, and %g):\n", base.sampling, finest);
  const double filter_samplings[2] = {base.sampling, finest};
  for (size_t k = 0; k < (finest != base.sampling ? 2u : 1u); ++k) {
    const double f = filter_samplings[k];
    for (const Filter filter : {Filter::Exact, Filter::Linear}) {
      if (filter == Filter::Linear && !a.sweep.filters_linearly(a.scene.info.type)) {
        std::printf("  filter     linear: the device cannot filter %s images linearly\n",
                    std::string(voxel_type_name(a.scene.info.type)).c_str());
        continue;
      }
      RenderSettings s = base;
      s.filter = filter;
      s.sampling = f;
      const std::string value = std::string(filter_name(filter)) + (f == base.sampling ? "" : " (f = " + number_text(f) + ")");
      a.add_row("filter", value, a.native(), a.block, s, filter == base.filter && f == base.sampling);
    }
  }
}

// The opacity-correction rows (issue 31 item 1): the exact correction per sample against the
// quality mode --opacity-correction table (VTK's way: the table corrected once for the view's
// nominal step), both at the scene's f with its filter; composite scenes only.
void opacity_rows(Axes& a) {
  if (a.base.blend != BlendMode::Composite) return;
  std::printf("opacity correction (f = %g):\n", a.base.sampling);
  for (const bool table : {false, true}) {
    RenderSettings s = a.base;
    s.opacity_table = table;
    a.add_row("opacity", table ? "table" : "exact", a.native(), a.block, s, table == a.base.opacity_table);
  }
}

// Levels of 2x means down to --levels or until the smallest side would fall under 8 voxels.
void level_rows(Axes& a) {
  std::printf("pyramid level (f = %g per level voxel):\n", a.base.sampling);
  DenseVolume level = a.scene.volume;
  for (unsigned l = 0; l < a.o.levels; ++l) {
    if (l > 0) {
      if (std::min({level.info.dims[0], level.info.dims[1], level.info.dims[2]}) < 8) break;
      level = downsample_2x(level);
    }
    const Variant& v = l == 0 ? a.native() : a.add_variant(level, a.scene.mapping, 1.0);
    a.add_row("level", std::to_string(l) + " (" + format_dims(v.volume.info.dims) + ")", v, a.block, a.base, l == 0);
  }
}

// The native precision and each lower one the type allows; returns why none was tried (or "").
std::string precision_rows(Axes& a) {
  const Scene& scene = a.scene;
  std::printf("voxel precision:\n");
  a.add_row("precision", std::string(voxel_type_name(scene.info.type)) + " (native)", a.native(), a.block, a.base, true);
  std::vector<VoxelType> lower;
  if (scene.info.type == VoxelType::Float32) lower = {VoxelType::UInt16, VoxelType::UInt8};
  if (scene.info.type == VoxelType::UInt16 || scene.info.type == VoxelType::Int16) lower = {VoxelType::UInt8};
  std::string note;
  if (lower.empty()) note = "the data are 8-bit: no lower precision to try";
  if (!(scene.hi > scene.lo)) {
    lower.clear();
    note = "the table's value range is empty: quantising it would lose everything";
  }
  for (VoxelType t : lower) {
    // Quantised over the table's range [lo, hi]: the same table serves, values outside clamp
    // to its ends as they do in the lookup. hi > lo here, so the gradient scale is finite.
    const double top = t == VoxelType::UInt8 ? 255.0 : 65535.0;
    const Variant& v = a.add_variant(quantize(scene.volume, t, scene.lo, scene.hi),
                                     make_value_mapping(t, 0, top, shader::kLutSize), top / (scene.hi - scene.lo));
    RenderSettings s = a.base;
    s.effects = rescaled(a.base.effects, v.gradient_scale);
    if (s.filter == Filter::Linear && !a.sweep.filters_linearly(t)) s.filter = Filter::Exact;
    a.add_row("precision", std::string(voxel_type_name(t)) + " (quantised)", v, a.block, s, false);
  }
  return note;
}

// The effect sets whose cost is measured: the same scene with no effect, each effect alone,
// and all of them.
std::vector<std::pair<std::string, Effects>> effect_sets(const Scene& scene, const Effects& scene_effects) {
  Effects all = scene_effects;
  all.shading = all.gradient_opacity = all.jitter = all.transfer_2d = true;
  if (all.gradient_points.empty()) all.gradient_points = {{0.0, 0.0}, {0.05 * (scene.hi - scene.lo), 1.0}};
  if (all.transfer_2d_rows.empty()) {
    // A 2D function from the scene's own: a fifth of its opacity where the data are flat, all of
    // it at steep gradients; its envelope is the scene's table, so the 1D gate is unchanged.
    TransferFunction faint = scene.tf;
    for (auto& p : faint.points) p.rgba[3] *= 0.2;
    all.transfer_2d_rows = {faint, scene.tf};
    all.transfer_2d_gradients = {0.0, 0.05 * (scene.hi - scene.lo)};
  }
  std::vector<std::pair<std::string, Effects>> sets;
  Effects none = all;
  none.shading = none.gradient_opacity = none.jitter = none.transfer_2d = false;
  sets.push_back({"none", none});
  for (int k = 0; k < 4; ++k) {
    Effects e = none;
    (k == 0 ? e.shading : k == 1 ? e.gradient_opacity : k == 2 ? e.jitter : e.transfer_2d) = true;
    sets.push_back({effects_label(e), e});
  }
  sets.push_back({effects_label(all), all});
  return sets;
}

// The effect sets interleaved with each other and with the two pipelines of the free check:
// the unshaded scene's variant (every effect specialised off) against the ray caster compiled
// without any effect code, and that variant once more against itself, which shows the noise.
// Fills the effect rows and the free check of `report`.
void effects_and_free_check(Axes& a, Report& report) {
  const auto sets = effect_sets(a.scene, a.base.effects);
  std::printf("effects and the free check: %zu pipelines interleaved, %u rounds x %u frames ...\n", sets.size() + 2,
              a.o.rounds, a.o.frames);
  std::vector<std::pair<RenderSettings, bool>> pipelines;
  for (const auto& [label, e] : sets) {
    RenderSettings s = a.base;
    s.effects = e;
    pipelines.push_back({s, false});
  }
  pipelines.push_back({pipelines[0].first, true});   // no effect code at all
  pipelines.push_back({pipelines[0].first, false});  // the unshaded variant again (noise)
  const auto times = a.sweep.interleaved(a.native(), a.block, pipelines);
  for (size_t k = 0; k < sets.size(); ++k) {
    Measured m;
    m.parameter = "effects";
    m.value = sets[k].first;
    m.frame_ms = median(times[k]);
    m.frame_ms_min = *std::min_element(times[k].begin(), times[k].end());
    m.frame_ms_max = *std::max_element(times[k].begin(), times[k].end());
    const FrameCounters c = a.sweep.count(a.native(), a.block, pipelines[k].first);
    m.samples_per_ray = c.rays ? double(c.volume_samples) / double(c.rays) : 0.0;
    std::printf("  effects    %-40s %9.2f ms (x %.2f)\n", m.value.c_str(), m.frame_ms, m.frame_ms / median(times[0]));
    report.effect_rows.push_back(m);
  }
  FreeCheck& f = report.free;
  f.with_code = times[0];
  f.without_code = times[sets.size()];
  f.again = times[sets.size() + 1];
  // Medians of rounds x frames >= 1 GPU timestamps each, which are positive.
  f.ratio = median(f.with_code) / median(f.without_code);
  f.noise_ratio = median(f.with_code) / median(f.again);
  std::printf("free check: with code %.3f ms, without %.3f ms: ratio %.3f (same pipeline twice: %.3f)\n",
              median(f.with_code), median(f.without_code), f.ratio, f.noise_ratio);
}

// The output paths, checked before anything is read: none is the scene file, none exists
// unless --force.
std::vector<std::string> checked_outputs(const SweepOptions& o) {
  const std::vector<std::string> outputs = {o.prefix + ".md", o.prefix + ".json", o.prefix + ".svg"};
  check_outputs(outputs, {.inputs = {o.scene_file}, .force = o.force});  // never the scene file itself
  return outputs;
}

// The scene's settings with the choices every command makes (resolve_choices) for this
// device; cell skipping stays off in the sweep. The scene's own ESS (--ess auto: anisotropic
// on a CPU device) serves every variant: skipping is exact, so only time depends on it.
RenderSettings base_settings(const Scene& scene, const Sweep& sweep, unsigned& block) {
  const RenderChoices choices =
      resolve_choices(scene, {sweep.cpu_device(), false, sweep.filters_linearly(scene.info.type)});
  RenderSettings base = scene.settings;
  base.filter = choices.settings.filter;
  base.ess = choices.settings.ess;
  block = choices.block;
  return base;
}

void run_sweep(const SweepOptions& o) {
  if (o.prefix.empty()) throw Error("sweep needs -o PREFIX (writes PREFIX.md, PREFIX.json and PREFIX.svg)");
  if (o.frames == 0 || o.rounds == 0) throw Error("--frames and --rounds must be at least 1");
  check_count(o.frames, kMaxFrames, "--frames");
  check_count(uint64_t(o.rounds) * o.frames, kMaxFrames, "--rounds x --frames");  // the free check keeps them all
  const std::vector<double> samplings = parse_list(o.samplings, "--samplings");
  const std::vector<std::string> outputs = checked_outputs(o);
  SceneDesc desc = read_scene_file(o.scene_file);
  desc.residency.mode = ResidencyMode::Dense;  // the reference and the variants need the voxels in memory
  Scene scene = load_scene(desc, outputs);
  // The sweep's axes (levels, precision, the opacity table) and its oracle are those of one channel.
  if (!scene.channels.empty())
    throw Error("sweep measures a volume of one channel; " + scene.input +
                " has several (`sparsecast convert --channel N` makes a file of one)");
  if (scene.volume.data.empty()) throw Error("sweep needs the volume in memory (dense residency)");
  Sweep sweep(scene, o);
  unsigned block = 0;
  const RenderSettings base = base_settings(scene, sweep, block);
  std::printf("sweep: %s (%s %s), %ux%u, ess %s, effects: %s\n", scene.input.c_str(), format_dims(scene.info.dims).c_str(),
              std::string(voxel_type_name(scene.info.type)).c_str(), base.width, base.height, ess_mode_name(base.ess),
              effects_label(base.effects).c_str());

  Report report{o, scene, sweep.device(), base, block};
  // Reference: the CPU oracle in double precision at a high sampling factor.
  RenderSettings ref_settings = base;
  ref_settings.sampling = o.reference_sampling;
  std::printf("reference: CPU oracle (double precision) at f = %g ...\n", o.reference_sampling);
  std::fflush(stdout);
  const auto t_ref = std::chrono::steady_clock::now();
  const ReferenceResult reference = reference_render(scene.volume, scene.lut, scene.mapping, scene.rays, ref_settings);
  report.reference_s = seconds_since(t_ref);
  report.reference_spr = double(reference.samples) / double(base.width * base.height);
  std::printf("reference: %.1f s, %.1f samples per pixel\n", report.reference_s, report.reference_spr);

  Axes axes{scene, o, sweep, base, block, reference.image};
  axes.add_variant(scene.volume, scene.mapping, 1.0);  // the native volume: a.native()
  sampling_rows(axes, samplings);
  block_rows(axes);
  filter_rows(axes, *std::max_element(samplings.begin(), samplings.end()));
  opacity_rows(axes);
  level_rows(axes);
  report.precision_note = precision_rows(axes);
  effects_and_free_check(axes, report);
  report.rows = std::move(axes.rows);
  write_reports(report);
}

}  // namespace

void add_sweep_command(CLI::App& app) {
  auto o = std::make_shared<SweepOptions>();
  CLI::App* cmd = app.add_subcommand(
      "sweep", "Accuracy against time: sampling factor, block size, pyramid level, precision and effects of one scene");
  cmd->add_option("scene", o->scene_file, "Scene file (JSON, docs/scenes.md)")->required();
  cmd->add_option("-o,--output", o->prefix, "Output prefix: writes PREFIX.md, PREFIX.json, PREFIX.svg")->required();
  cmd->add_option("--frames", o->frames, "Timed frames per measurement")->capture_default_str();
  cmd->add_option("--rounds", o->rounds, "Interleaved rounds of the free-effects check")->capture_default_str();
  cmd->add_option("--samplings", o->samplings, "Sampling factors to sweep")->capture_default_str();
  cmd->add_option("--levels", o->levels, "Pyramid levels to sweep (2x means)")->capture_default_str();
  cmd->add_option("--reference-sampling", o->reference_sampling, "Sampling factor of the CPU reference")->capture_default_str();
  cmd->add_flag("--force", o->force, "Overwrite existing outputs");
  cmd->callback([o] { run_sweep(*o); });
}

}  // namespace sparsecast::app
