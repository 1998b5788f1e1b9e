// `sparsecast sweep SCENE -o PREFIX`: what accuracy costs in time (issue 6). Renders the scene
// over sampling factor, block size, pyramid level and voxel precision, measures frame time and
// the error against the CPU oracle (double precision, high f), the cost of each effect, and
// whether effects that are not asked for are free; writes PREFIX.md, PREFIX.json, PREFIX.svg.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "core/atomic_file.hpp"
#include "app/render_setup.hpp"
#include "app/scene_file.hpp"
#include "core/error.hpp"
#include "core/image.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"

namespace sparsecast::app {
namespace {

using nlohmann::json;

struct SweepOptions {
  std::string scene_file, prefix, samplings = "0.25,0.5,1,2,4,8";
  unsigned frames = 5, levels = 3, rounds = 7;
  double reference_sampling = 8.0;
  bool force = false;
};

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

struct Measured {
  std::string parameter, value;
  double frame_ms = 0, frame_ms_min = 0, frame_ms_max = 0, samples_per_ray = 0;
  bool has_error = false;
  bool baseline = false;  // the scene's own settings (the point every curve passes through)
  ImageError error;
  std::string note;
};

json to_json(const Measured& m) {
  json j = {{"parameter", m.parameter},          {"value", m.value},
            {"frame_ms_median", m.frame_ms},     {"frame_ms_min", m.frame_ms_min},
            {"frame_ms_max", m.frame_ms_max},    {"samples_per_ray", m.samples_per_ray}};
  if (m.has_error)
    j["error"] = {{"rmse", m.error.rmse},
                  {"max_abs", m.error.max_abs},
                  {"psnr_db", std::isfinite(m.error.psnr_db) ? json(m.error.psnr_db) : json(nullptr)},
                  {"share_over_1_255", m.error.share_over_1_255}};
  if (!m.note.empty()) j["note"] = m.note;
  if (m.baseline) j["scene_settings"] = true;
  return j;
}

class Sweep {
 public:
  Sweep(const Scene& scene, const SweepOptions& o) : scene_(scene), o_(o), context_(context_options()), renderer_(context_) {}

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
        renderer_.use_build_without_effects(pipelines[k].second);
        const auto ms = time_frames_batched(renderer_, rays, s, o_.frames);
        times[k].insert(times[k].end(), ms.begin(), ms.end());
      }
    renderer_.use_build_without_effects(false);
    return times;
  }

  FrameCounters count(const Variant& v, unsigned block, const RenderSettings& s) {
    upload(v, block);
    return renderer_.count(rays_for(v, s), s);
  }

  std::string device() const { return context_.device_name(); }
  bool filters_linearly(VoxelType type) const { return renderer_.filters_linearly(type); }
  Filter auto_filter(VoxelType type) const { return renderer_.auto_filter(type); }
  bool cpu_device() const { return context_.is_cpu_device(); }

 private:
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

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// Error (RMSE, log) against frame time (log), one polyline per swept parameter.
std::string plot_svg(const std::vector<Measured>& rows, const std::string& title) {
  const std::vector<std::pair<std::string, std::string>> series = {
      {"sampling", "#1f77b4"}, {"block", "#2ca02c"}, {"level", "#d62728"}, {"precision", "#9467bd"}};
  double x0 = 1e300, x1 = 0, y0 = 1e300, y1 = 0;
  for (const auto& r : rows) {
    if (!r.has_error) continue;
    x0 = std::min(x0, r.frame_ms), x1 = std::max(x1, r.frame_ms);
    const double e = std::max(r.error.rmse, 1e-7);
    y0 = std::min(y0, e), y1 = std::max(y1, e);
  }
  if (!(x1 > 0)) return "";
  x0 = std::pow(10, std::floor(std::log10(x0))), x1 = std::pow(10, std::ceil(std::log10(x1)));
  y0 = std::pow(10, std::floor(std::log10(y0))), y1 = std::pow(10, std::ceil(std::log10(y1)));
  if (y1 <= y0) y1 = y0 * 10;
  if (x1 <= x0) x1 = x0 * 10;
  const double W = 720, H = 480, L = 80, R = 170, T = 40, B = 60;
  auto px = [&](double x) { return L + (std::log10(x) - std::log10(x0)) / (std::log10(x1) - std::log10(x0)) * (W - L - R); };
  auto py = [&](double y) {
    return H - B - (std::log10(std::max(y, 1e-7)) - std::log10(y0)) / (std::log10(y1) - std::log10(y0)) * (H - T - B);
  };
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  s << "<text x=\"" << W / 2 << "\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">" << title << "</text>\n";
  for (double x = x0; x <= x1 * 1.0001; x *= 10) {
    s << "<line x1=\"" << px(x) << "\" y1=\"" << T << "\" x2=\"" << px(x) << "\" y2=\"" << H - B
      << "\" stroke=\"#ddd\"/>\n<text x=\"" << px(x) << "\" y=\"" << H - B + 16 << "\" text-anchor=\"middle\">"
      << number_text(x) << "</text>\n";
  }
  for (double y = y0; y <= y1 * 1.0001; y *= 10) {
    s << "<line x1=\"" << L << "\" y1=\"" << py(y) << "\" x2=\"" << W - R << "\" y2=\"" << py(y)
      << "\" stroke=\"#ddd\"/>\n<text x=\"" << L - 6 << "\" y=\"" << py(y) + 4 << "\" text-anchor=\"end\">"
      << number_text(y) << "</text>\n";
  }
  s << "<text x=\"" << (L + W - R) / 2 << "\" y=\"" << H - 18 << "\" text-anchor=\"middle\">frame time, ms (median, log)</text>\n";
  s << "<text transform=\"translate(20," << (T + H - B) / 2 << ") rotate(-90)\" text-anchor=\"middle\">RMSE against the reference (log)</text>\n";
  int legend = 0;
  for (const auto& [name, colour] : series) {
    std::string points;
    std::ostringstream marks;
    for (const auto& r : rows)
      if (r.parameter == name && r.has_error) {
        points += std::to_string(px(r.frame_ms)) + "," + std::to_string(py(r.error.rmse)) + " ";
        if (r.baseline) continue;  // labelled once, below
        marks << "<circle cx=\"" << px(r.frame_ms) << "\" cy=\"" << py(r.error.rmse) << "\" r=\"3.5\" fill=\"" << colour
              << "\"/><text x=\"" << px(r.frame_ms) + 5 << "\" y=\"" << py(r.error.rmse) + (name == "precision" ? 15 : -5)
              << "\" fill=\"" << colour
              << "\" font-size=\"10\">" << r.value << "</text>\n";
      }
    if (points.empty()) continue;
    s << "<polyline fill=\"none\" stroke=\"" << colour << "\" stroke-width=\"1.5\" points=\"" << points << "\"/>\n"
      << marks.str();
    s << "<rect x=\"" << W - R + 15 << "\" y=\"" << T + 20 * legend << "\" width=\"12\" height=\"12\" fill=\"" << colour
      << "\"/><text x=\"" << W - R + 32 << "\" y=\"" << T + 20 * legend + 11 << "\">" << name << "</text>\n";
    ++legend;
  }
  for (const auto& r : rows)
    if (r.baseline && r.parameter == "sampling") {
      s << "<circle cx=\"" << px(r.frame_ms) << "\" cy=\"" << py(r.error.rmse)
        << "\" r=\"5\" fill=\"none\" stroke=\"black\" stroke-width=\"1.5\"/><text x=\"" << px(r.frame_ms) - 8
        << "\" y=\"" << py(r.error.rmse) + 18 << "\" text-anchor=\"end\" font-size=\"10\">the scene's settings</text>\n";
    }
  s << "</svg>\n";
  return s.str();
}

std::string effects_label(const Effects& e) {
  std::string s;
  if (e.shading) s += "shading";
  if (e.gradient_opacity) s += std::string(s.empty() ? "" : " + ") + "gradient opacity";
  if (e.jitter) s += std::string(s.empty() ? "" : " + ") + "jitter";
  if (e.transfer_2d) s += std::string(s.empty() ? "" : " + ") + "2D transfer function";
  return s.empty() ? "none" : s;
}

void run_sweep(const SweepOptions& o) {
  if (o.prefix.empty()) throw Error("sweep needs -o PREFIX (writes PREFIX.md, PREFIX.json and PREFIX.svg)");
  if (o.frames == 0 || o.rounds == 0) throw Error("--frames and --rounds must be at least 1");
  check_count(o.frames, kMaxFrames, "--frames");
  check_count(uint64_t(o.rounds) * o.frames, kMaxFrames, "--rounds x --frames");  // the free check keeps them all
  const std::vector<double> samplings = parse_list(o.samplings, "--samplings");
  const std::vector<std::string> outputs = {o.prefix + ".md", o.prefix + ".json", o.prefix + ".svg"};
  check_outputs(outputs, {.inputs = {o.scene_file}, .force = o.force});  // never the scene file itself
  SceneOptions so;
  so.scene = o.scene_file;
  so = merge_scene_file(so);
  so.scene.clear();
  so.residency = "dense";  // the reference and the variants need the voxels in memory, whatever the scene says
  Scene scene = load_scene(so, outputs);
  if (scene.volume.data.empty()) throw Error("sweep needs the volume in memory (dense residency)");
  RenderSettings base = scene.settings;
  // The scene's own ESS (--ess auto: anisotropic on a CPU device) for every variant: skipping is exact, so only
  // time depends on it.
  const Effects scene_effects = base.effects;
  std::printf("sweep: %s (%s %s), %ux%u, ess %s, effects: %s\n", scene.input.c_str(), format_dims(scene.info.dims).c_str(),
              std::string(voxel_type_name(scene.info.type)).c_str(), base.width, base.height, ess_mode_name(base.ess),
              effects_label(scene_effects).c_str());

  // Reference: the CPU oracle in double precision at a high sampling factor.
  RenderSettings ref_settings = base;
  ref_settings.sampling = o.reference_sampling;
  std::printf("reference: CPU oracle (double precision) at f = %g ...\n", o.reference_sampling);
  std::fflush(stdout);
  const auto t_ref = std::chrono::steady_clock::now();
  const ReferenceResult reference = reference_render(scene.volume, scene.lut, scene.mapping, scene.rays, ref_settings);
  const double reference_s = seconds_since(t_ref);
  const double reference_spr = double(reference.samples) / double(base.width * base.height);
  std::printf("reference: %.1f s, %.1f samples per pixel\n", reference_s, reference_spr);

  Sweep sweep(scene, o);
  if (scene.filter_auto) base.filter = sweep.auto_filter(scene.info.type);
  if (scene.ess_auto) base.ess = auto_ess_mode(sweep.cpu_device(), false);
  const unsigned block =
      scene.block_auto ? auto_dense_block_size(scene.info.dims, sweep.cpu_device(), base.ess != EssMode::None) : scene.block;
  std::vector<Measured> rows;
  std::vector<std::unique_ptr<Variant>> variants;
  auto add_variant = [&](DenseVolume v, ValueMapping m, double gradient_scale) -> const Variant& {
    variants.push_back(std::make_unique<Variant>(Variant{std::move(v), m, gradient_scale}));
    return *variants.back();
  };
  const Variant& native = add_variant(scene.volume, scene.mapping, 1.0);

  std::printf("sampling factor f:\n");
  for (double f : samplings) {
    RenderSettings s = base;
    s.sampling = f;
    validate(s);
    rows.push_back(sweep.measure("sampling", number_text(f), native, block, s, &reference.image));
    rows.back().baseline = f == base.sampling;
  }
  std::printf("block size B (f = %g):\n", base.sampling);
  for (unsigned b : {1u, 2u, 4u, 8u, 16u}) {
    rows.push_back(sweep.measure("block", std::to_string(b), native, b, base, &reference.image));
    rows.back().baseline = b == block;
  }
  // The filter rows: the product default (--filter auto) is linear where the device filters the
  // format; these rows are the measurement behind that choice (RMSE within 1/255 of the oracle).
  // At the scene's f and at the finest f of the sweep, where the sampling's own error is small
  // and what is left is the filter's.
  const double finest = *std::max_element(samplings.begin(), samplings.end());
  std::printf("filter (f = %g, and %g):\n", base.sampling, finest);
  const double filter_samplings[2] = {base.sampling, finest};
  for (size_t k = 0; k < (finest != base.sampling ? 2u : 1u); ++k) {
    const double f = filter_samplings[k];
    for (const Filter filter : {Filter::Exact, Filter::Linear}) {
      if (filter == Filter::Linear && !sweep.filters_linearly(scene.info.type)) {
        std::printf("  filter     linear: the device cannot filter %s images linearly\n",
                    std::string(voxel_type_name(scene.info.type)).c_str());
        continue;
      }
      RenderSettings s = base;
      s.filter = filter;
      s.sampling = f;
      const std::string value = std::string(filter_name(filter)) + (f == base.sampling ? "" : " (f = " + number_text(f) + ")");
      rows.push_back(sweep.measure("filter", value, native, block, s, &reference.image));
      rows.back().baseline = filter == base.filter && f == base.sampling;
    }
  }
  std::printf("pyramid level (f = %g per level voxel):\n", base.sampling);
  {
    DenseVolume level = scene.volume;
    for (unsigned l = 0; l < o.levels; ++l) {
      if (l > 0) {
        if (std::min({level.info.dims[0], level.info.dims[1], level.info.dims[2]}) < 8) break;
        level = downsample_2x(level);
      }
      const Variant& v = l == 0 ? native : add_variant(level, scene.mapping, 1.0);
      rows.push_back(sweep.measure("level", std::to_string(l) + " (" + format_dims(v.volume.info.dims) + ")", v, block, base,
                                   &reference.image));
      rows.back().baseline = l == 0;
    }
  }
  std::printf("voxel precision:\n");
  rows.push_back(sweep.measure("precision", std::string(voxel_type_name(scene.info.type)) + " (native)", native, block, base,
                               &reference.image));
  rows.back().baseline = true;
  std::vector<VoxelType> lower;
  if (scene.info.type == VoxelType::Float32) lower = {VoxelType::UInt16, VoxelType::UInt8};
  if (scene.info.type == VoxelType::UInt16 || scene.info.type == VoxelType::Int16) lower = {VoxelType::UInt8};
  std::string precision_note;
  if (lower.empty()) precision_note = "the data are 8-bit: no lower precision to try";
  if (!(scene.hi > scene.lo)) {
    lower.clear();
    precision_note = "the table's value range is empty: quantising it would lose everything";
  }
  for (VoxelType t : lower) {
    // Quantised over the table's range [lo, hi]: the same table serves, values outside clamp
    // to its ends as they do in the lookup.
    const double top = t == VoxelType::UInt8 ? 255.0 : 65535.0;
    const Variant& v = add_variant(quantize(scene.volume, t, scene.lo, scene.hi), make_value_mapping(t, 0, top, shader::kLutSize),
                                   top / (scene.hi - scene.lo));
    RenderSettings s = base;
    s.effects = rescaled(scene_effects, v.gradient_scale);
    if (s.filter == Filter::Linear && !sweep.filters_linearly(t)) s.filter = Filter::Exact;
    rows.push_back(sweep.measure("precision", std::string(voxel_type_name(t)) + " (quantised)", v, block, s, &reference.image));
  }

  // Per-effect cost: the same scene with no effect, each effect alone, and all of them.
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
  std::vector<std::pair<std::string, Effects>> effect_sets;
  Effects none = all;
  none.shading = none.gradient_opacity = none.jitter = none.transfer_2d = false;
  effect_sets.push_back({"none", none});
  for (int k = 0; k < 4; ++k) {
    Effects e = none;
    (k == 0 ? e.shading : k == 1 ? e.gradient_opacity : k == 2 ? e.jitter : e.transfer_2d) = true;
    effect_sets.push_back({effects_label(e), e});
  }
  effect_sets.push_back({effects_label(all), all});
  // Interleaved with each other and with the two pipelines of the free check: the unshaded
  // scene's variant (every effect specialised off) against the ray caster compiled without any
  // effect code, and that variant once more against itself, which shows the noise.
  std::printf("effects and the free check: %zu pipelines interleaved, %u rounds x %u frames ...\n", effect_sets.size() + 2,
              o.rounds, o.frames);
  std::vector<std::pair<RenderSettings, bool>> pipelines;
  for (const auto& [label, e] : effect_sets) {
    RenderSettings s = base;
    s.effects = e;
    pipelines.push_back({s, false});
  }
  pipelines.push_back({pipelines[0].first, true});   // no effect code at all
  pipelines.push_back({pipelines[0].first, false});  // the unshaded variant again (noise)
  const auto times = sweep.interleaved(native, block, pipelines);
  std::vector<Measured> effect_rows;
  for (size_t k = 0; k < effect_sets.size(); ++k) {
    Measured m;
    m.parameter = "effects";
    m.value = effect_sets[k].first;
    m.frame_ms = median(times[k]);
    m.frame_ms_min = *std::min_element(times[k].begin(), times[k].end());
    m.frame_ms_max = *std::max_element(times[k].begin(), times[k].end());
    const FrameCounters c = sweep.count(native, block, pipelines[k].first);
    m.samples_per_ray = c.rays ? double(c.volume_samples) / double(c.rays) : 0.0;
    std::printf("  effects    %-40s %9.2f ms (x %.2f)\n", m.value.c_str(), m.frame_ms, m.frame_ms / median(times[0]));
    effect_rows.push_back(m);
  }
  const std::vector<double>& with_code = times[0];
  const std::vector<double>& without_code = times[effect_sets.size()];
  const std::vector<double>& again = times[effect_sets.size() + 1];
  const double free_ratio = median(with_code) / median(without_code);
  const double noise_ratio = median(with_code) / median(again);
  auto spread = [](const std::vector<double>& v) {
    std::vector<double> s = v;
    std::sort(s.begin(), s.end());
    return std::pair<double, double>{s[s.size() / 10], s[s.size() - 1 - s.size() / 10]};
  };
  std::printf("free check: with code %.3f ms, without %.3f ms: ratio %.3f (same pipeline twice: %.3f)\n",
              median(with_code), median(without_code), free_ratio, noise_ratio);

  // --- Reports ---
  const std::string name = std::filesystem::path(o.prefix).filename().string();
  json report = {
      {"scene_file", o.scene_file},
      {"volume", {{"path", scene.input}, {"dims", scene.info.dims}, {"type", voxel_type_name(scene.info.type)},
                  {"value_range", {scene.lo, scene.hi}}}},
      {"device", sweep.device()},
      {"image", {base.width, base.height}},
      {"ess", ess_mode_name(base.ess)},
      {"filter", filter_name(base.filter)},
      {"block", block},
      {"sampling", base.sampling},
      {"ert", base.early_ray_termination},
      {"ert_threshold", base.ert_threshold},
      {"effects", effects_json(scene_effects)},
      {"frames_per_measurement", o.frames},
      {"reference", {{"renderer", "CPU oracle, double precision"}, {"sampling", o.reference_sampling},
                     {"seconds", reference_s}, {"samples_per_pixel", reference_spr}}},
      {"rows", json::array()},
      {"effect_cost", json::array()},
      {"free_check", {{"with_effect_code_ms", with_code}, {"without_effect_code_ms", without_code},
                      {"same_pipeline_again_ms", again}, {"ratio_of_medians", free_ratio},
                      {"same_pipeline_ratio_of_medians", noise_ratio}, {"rounds", o.rounds}}},
  };
  if (!precision_note.empty()) report["precision_note"] = precision_note;
  for (const auto& r : rows) report["rows"].push_back(to_json(r));
  for (const auto& r : effect_rows) report["effect_cost"].push_back(to_json(r));

  std::ostringstream md;
  char line[512];
  md << "# Accuracy against time: " << std::filesystem::path(scene.input).filename().string() << "\n\n";
  // The command that reproduces this report (from the folder it ran in), non-default options included.
  std::string command = "build/sparsecast sweep " + o.scene_file + " -o " + o.prefix + " --force";
  const SweepOptions defaults;
  if (o.frames != defaults.frames) command += " --frames " + std::to_string(o.frames);
  if (o.rounds != defaults.rounds) command += " --rounds " + std::to_string(o.rounds);
  if (o.levels != defaults.levels) command += " --levels " + std::to_string(o.levels);
  if (o.samplings != defaults.samplings) command += " --samplings " + o.samplings;
  if (o.reference_sampling != defaults.reference_sampling)
    command += " --reference-sampling " + number_text(o.reference_sampling);
  md << "Reproduce (from the folder it ran in; for the committed reports the repository root, with `../shared` "
        "beside it): `"
     << command << "`. Device: " << sweep.device() << ".\n\n";
  md << "Volume " << format_dims(scene.info.dims) << " " << voxel_type_name(scene.info.type) << ", table range ["
     << number_text(scene.lo) << ", " << number_text(scene.hi) << "]; image " << base.width << "x" << base.height
     << "; ESS " << ess_mode_name(base.ess) << ", filter " << filter_name(base.filter) << ", ERT " << (base.early_ray_termination ? "on" : "off") << " ("
     << number_text(base.ert_threshold) << "); scene effects: " << effects_label(scene_effects) << ".\n\n";
  std::snprintf(line, sizeof line,
                "Reference: the CPU oracle in double precision at f = %g, native precision, level 0, with the scene's "
                "effects (%.1f s, %.0f samples per pixel: the oracle samples every position, it does not skip). Errors are over the colour channels as the PNG shows them "
                "(clamped to [0, 1]). Frame times are GPU timestamps, median of %u frames after a warm-up.\n\n",
                o.reference_sampling, reference_s, reference_spr, o.frames);
  md << line << "![error against frame time](" << name << ".svg)\n";
  const std::vector<std::pair<std::string, std::string>> sections = {
      {"sampling", "Sampling factor f (Eqn 2)"}, {"block", "Block size B"},
      {"level", "Pyramid level (2x means; the same f per level voxel)"}, {"precision", "Voxel precision"}};
  for (const auto& [key, title] : sections) {
    md << "\n## " << title << "\n\n| " << key
       << " | frame ms (median) | min..max | samples/ray | RMSE | max abs | PSNR dB | pixels > 1/255 |\n"
          "|---|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const auto& r : rows)
      if (r.parameter == key) {
        std::snprintf(line, sizeof line, "| %s | %.2f | %.2f..%.2f | %.1f | %.2e | %.4f | %.1f | %.2f %% |\n", r.value.c_str(),
                      r.frame_ms, r.frame_ms_min, r.frame_ms_max, r.samples_per_ray, r.error.rmse, r.error.max_abs,
                      r.error.psnr_db, 100 * r.error.share_over_1_255);
        md << line;
      }
    if (key == "precision" && !precision_note.empty()) md << "\n" << precision_note << ".\n";
  }
  md << "\n## Cost of each effect\n\nThe same scene and camera, f = " << number_text(base.sampling)
     << ", each effect alone and all together, interleaved " << o.rounds << " rounds x " << o.frames
     << " frames (frame time only: the reference has the scene's own effects).\n\n"
        "| effects | frame ms (median) | min..max | x none |\n|---|---:|---:|---:|\n";
  for (const auto& r : effect_rows) {
    std::snprintf(line, sizeof line, "| %s | %.2f | %.2f..%.2f | %.2f |\n", r.value.c_str(), r.frame_ms, r.frame_ms_min,
                  r.frame_ms_max, r.frame_ms / effect_rows[0].frame_ms);
    md << line;
  }
  const auto [w_lo, w_hi] = spread(with_code);
  const auto [n_lo, n_hi] = spread(without_code);
  md << "\n## Effects not asked for are free\n\nThe unshaded scene rendered by the pipeline specialised with every "
        "effect off, against the ray caster compiled without any effect code (`raycast_noeffects`), interleaved "
     << o.rounds << " rounds x " << o.frames << " frames on the same warm device; and the first pipeline against itself, "
        "which shows the noise.\n\n| pipeline | median ms | 10th..90th percentile |\n|---|---:|---:|\n";
  std::snprintf(line, sizeof line, "| effects specialised off | %.3f | %.3f..%.3f |\n| no effect code at all | %.3f | %.3f..%.3f |\n",
                median(with_code), w_lo, w_hi, median(without_code), n_lo, n_hi);
  md << line;
  std::snprintf(line, sizeof line,
                "\nRatio of medians: **%.3f** (the same pipeline against itself: %.3f). Both render bit-identical "
                "images (tested: `EffectsNotAskedForChangeNoBitAgainstTheBuildWithoutThem`).\n",
                free_ratio, noise_ratio);
  md << line;

  write_text_file(o.prefix + ".json", json_text(report));
  write_text_file(o.prefix + ".svg", plot_svg(rows, "Error against time: " + std::filesystem::path(scene.input).filename().string()));
  write_text_file(o.prefix + ".md", md.str());
  std::printf("wrote %s.md, %s.json, %s.svg\n", o.prefix.c_str(), o.prefix.c_str(), o.prefix.c_str());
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
