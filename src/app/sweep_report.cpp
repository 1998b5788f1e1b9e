// The sweep's reports (sweep_report.hpp): PREFIX.json (every number), PREFIX.md (the tables
// and the command that reproduces them) and PREFIX.svg (error against frame time).
#include "app/sweep_report.hpp"

#include "app/cli_common.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

#include "app/report.hpp"
#include "scene/scene_desc.hpp"

namespace sparsecast::app::sweep {
namespace {

using nlohmann::json;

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

json report_json(const Report& r) {
  const SweepOptions& o = r.options;
  const Scene& scene = r.scene;
  const RenderSettings& base = r.base;
  json report = {
      {"scene_file", o.scene_file},
      {"volume", {{"path", scene.input}, {"dims", scene.info.dims}, {"type", voxel_type_name(scene.info.type)},
                  {"value_range", {scene.lo, scene.hi}}}},
      {"device", r.device},
      {"image", {base.width, base.height}},
      {"ess", ess_mode_name(base.ess)},
      {"filter", filter_name(base.filter)},
      {"block", r.block},
      {"sampling", base.sampling},
      {"ert", base.early_ray_termination},
      {"ert_threshold", base.ert_threshold},
      {"effects", effects_json(base.effects)},
      {"frames_per_measurement", o.frames},
      {"reference", {{"renderer", "CPU oracle, double precision"}, {"sampling", o.reference_sampling},
                     {"seconds", r.reference_s}, {"samples_per_pixel", r.reference_spr}}},
      {"rows", json::array()},
      {"effect_cost", json::array()},
      {"free_check", {{"with_effect_code_ms", r.free.with_code}, {"without_effect_code_ms", r.free.without_code},
                      {"same_pipeline_again_ms", r.free.again}, {"ratio_of_medians", r.free.ratio},
                      {"same_pipeline_ratio_of_medians", r.free.noise_ratio}, {"rounds", o.rounds}}},
  };
  if (!r.precision_note.empty()) report["precision_note"] = r.precision_note;
  for (const auto& m : r.rows) report["rows"].push_back(to_json(m));
  for (const auto& m : r.effect_rows) report["effect_cost"].push_back(to_json(m));
  return report;
}

// --- The SVG plot: error (RMSE, log) against frame time (log), one polyline per axis ---

// Decades that hold every measured point, and the map from values to pixels.
struct LogAxes {
  static constexpr double W = 720, H = 480, L = 80, R = 170, T = 40, B = 60;
  double x0 = 1e300, x1 = 0, y0 = 1e300, y1 = 0;
  double px(double x) const {
    return L + (std::log10(x) - std::log10(x0)) / (std::log10(x1) - std::log10(x0)) * (W - L - R);
  }
  double py(double y) const {
    return H - B - (std::log10(std::max(y, 1e-7)) - std::log10(y0)) / (std::log10(y1) - std::log10(y0)) * (H - T - B);
  }
};

// False where no row has an error (nothing to plot). The RMSE is floored at 1e-7 so that an
// exact row (RMSE 0) still has a logarithm; the ends are rounded out to whole decades, and an
// axis whose points all lie in one decade gets the next one, so neither range is empty (no
// division by zero in px, py).
bool fit(const std::vector<Measured>& rows, LogAxes& a) {
  for (const auto& r : rows) {
    if (!r.has_error) continue;
    a.x0 = std::min(a.x0, r.frame_ms), a.x1 = std::max(a.x1, r.frame_ms);
    const double e = std::max(r.error.rmse, 1e-7);
    a.y0 = std::min(a.y0, e), a.y1 = std::max(a.y1, e);
  }
  if (!(a.x1 > 0)) return false;
  a.x0 = std::pow(10, std::floor(std::log10(a.x0))), a.x1 = std::pow(10, std::ceil(std::log10(a.x1)));
  a.y0 = std::pow(10, std::floor(std::log10(a.y0))), a.y1 = std::pow(10, std::ceil(std::log10(a.y1)));
  if (a.y1 <= a.y0) a.y1 = a.y0 * 10;
  if (a.x1 <= a.x0) a.x1 = a.x0 * 10;
  return true;
}

// The frame, the title, a grid line and label per decade, and the axis titles.
void plot_frame(std::ostream& s, const LogAxes& a, const std::string& title) {
  const double W = a.W, H = a.H, L = a.L, R = a.R, T = a.T, B = a.B;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  s << "<text x=\"" << W / 2 << "\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">" << title << "</text>\n";
  for (double x = a.x0; x <= a.x1 * 1.0001; x *= 10) {
    s << "<line x1=\"" << a.px(x) << "\" y1=\"" << T << "\" x2=\"" << a.px(x) << "\" y2=\"" << H - B
      << "\" stroke=\"#ddd\"/>\n<text x=\"" << a.px(x) << "\" y=\"" << H - B + 16 << "\" text-anchor=\"middle\">"
      << number_text(x) << "</text>\n";
  }
  for (double y = a.y0; y <= a.y1 * 1.0001; y *= 10) {
    s << "<line x1=\"" << L << "\" y1=\"" << a.py(y) << "\" x2=\"" << W - R << "\" y2=\"" << a.py(y)
      << "\" stroke=\"#ddd\"/>\n<text x=\"" << L - 6 << "\" y=\"" << a.py(y) + 4 << "\" text-anchor=\"end\">"
      << number_text(y) << "</text>\n";
  }
  s << "<text x=\"" << (L + W - R) / 2 << "\" y=\"" << H - 18 << "\" text-anchor=\"middle\">frame time, ms (median, log)</text>\n";
  s << "<text transform=\"translate(20," << (T + H - B) / 2 << ") rotate(-90)\" text-anchor=\"middle\">RMSE against the reference (log)</text>\n";
}

// One axis's polyline, its labelled points and its legend entry; false where it has no point.
bool plot_series(std::ostream& s, const LogAxes& a, const std::vector<Measured>& rows, const std::string& name,
                 const std::string& colour, int legend) {
  std::string points;
  std::ostringstream marks;
  for (const auto& r : rows)
    if (r.parameter == name && r.has_error) {
      points += std::to_string(a.px(r.frame_ms)) + "," + std::to_string(a.py(r.error.rmse)) + " ";
      if (r.baseline) continue;  // labelled once, in plot_svg
      marks << "<circle cx=\"" << a.px(r.frame_ms) << "\" cy=\"" << a.py(r.error.rmse) << "\" r=\"3.5\" fill=\"" << colour
            << "\"/><text x=\"" << a.px(r.frame_ms) + 5 << "\" y=\"" << a.py(r.error.rmse) + (name == "precision" ? 15 : -5)
            << "\" fill=\"" << colour
            << "\" font-size=\"10\">" << r.value << "</text>\n";
    }
  if (points.empty()) return false;
  s << "<polyline fill=\"none\" stroke=\"" << colour << "\" stroke-width=\"1.5\" points=\"" << points << "\"/>\n"
    << marks.str();
  s << "<rect x=\"" << a.W - a.R + 15 << "\" y=\"" << a.T + 20 * legend << "\" width=\"12\" height=\"12\" fill=\"" << colour
    << "\"/><text x=\"" << a.W - a.R + 32 << "\" y=\"" << a.T + 20 * legend + 11 << "\">" << name << "</text>\n";
  return true;
}

std::string plot_svg(const std::vector<Measured>& rows, const std::string& title) {
  const std::vector<std::pair<std::string, std::string>> series = {
      {"sampling", "#1f77b4"}, {"block", "#2ca02c"}, {"level", "#d62728"}, {"precision", "#9467bd"}};
  LogAxes a;
  if (!fit(rows, a)) return "";
  std::ostringstream s;
  plot_frame(s, a, title);
  int legend = 0;
  for (const auto& [name, colour] : series)
    if (plot_series(s, a, rows, name, colour, legend)) ++legend;
  for (const auto& r : rows)
    if (r.baseline && r.parameter == "sampling") {
      s << "<circle cx=\"" << a.px(r.frame_ms) << "\" cy=\"" << a.py(r.error.rmse)
        << "\" r=\"5\" fill=\"none\" stroke=\"black\" stroke-width=\"1.5\"/><text x=\"" << a.px(r.frame_ms) - 8
        << "\" y=\"" << a.py(r.error.rmse) + 18 << "\" text-anchor=\"end\" font-size=\"10\">the scene's settings</text>\n";
    }
  s << "</svg>\n";
  return s.str();
}

// --- The Markdown report ---

// The command that reproduces the report (from the folder it ran in), non-default options included.
std::string reproduce_command(const SweepOptions& o) {
  std::string command = "build/sparsecast sweep " + o.scene_file + " -o " + o.prefix + " --force";
  const SweepOptions defaults;
  if (o.frames != defaults.frames) command += " --frames " + std::to_string(o.frames);
  if (o.rounds != defaults.rounds) command += " --rounds " + std::to_string(o.rounds);
  if (o.levels != defaults.levels) command += " --levels " + std::to_string(o.levels);
  if (o.samplings != defaults.samplings) command += " --samplings " + o.samplings;
  if (o.reference_sampling != defaults.reference_sampling)
    command += " --reference-sampling " + number_text(o.reference_sampling);
  return command;
}

// Title, how to reproduce, the scene's settings, the reference, and the plot.
void markdown_head(std::ostream& md, const Report& r) {
  const SweepOptions& o = r.options;
  const Scene& scene = r.scene;
  const RenderSettings& base = r.base;
  md << "# Accuracy against time: " << std::filesystem::path(scene.input).filename().string() << "\n\n";
  md << "Reproduce (from the folder it ran in; for the committed reports the repository root, with `../shared` "
        "beside it): `"
     << reproduce_command(o) << "`. Device: " << r.device << ".\n\n";
  md << "Volume " << format_dims(scene.info.dims) << " " << voxel_type_name(scene.info.type) << ", table range ["
     << number_text(scene.lo) << ", " << number_text(scene.hi) << "]; image " << base.width << "x" << base.height
     << "; ESS " << ess_mode_name(base.ess) << ", filter " << filter_name(base.filter) << ", ERT " << (base.early_ray_termination ? "on" : "off") << " ("
     << number_text(base.ert_threshold) << "); scene effects: " << effects_label(base.effects) << ".\n\n";
  char line[512];
  std::snprintf(line, sizeof line,
                "Reference: the CPU oracle in double precision at f = %g, native precision, level 0, with the scene's "
                "effects (%.1f s, %.0f samples per pixel: the oracle samples every position, it does not skip). Errors are over the colour channels as the PNG shows them "
                "(clamped to [0, 1]). Frame times are GPU timestamps, median of %u frames after a warm-up.\n\n",
                o.reference_sampling, r.reference_s, r.reference_spr, o.frames);
  md << line << "![error against frame time](" << std::filesystem::path(o.prefix).filename().string() << ".svg)\n";
}

// One table per swept axis.
void markdown_axes(std::ostream& md, const Report& r) {
  const std::vector<std::pair<std::string, std::string>> sections = {
      {"sampling", "Sampling factor f (Eqn 2)"}, {"block", "Block size B"},
      {"level", "Pyramid level (2x means; the same f per level voxel)"}, {"precision", "Voxel precision"}};
  char line[512];
  for (const auto& [key, title] : sections) {
    md << "\n## " << title << "\n\n| " << key
       << " | frame ms (median) | min..max | samples/ray | RMSE | max abs | PSNR dB | pixels > 1/255 |\n"
          "|---|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const auto& m : r.rows)
      if (m.parameter == key) {
        std::snprintf(line, sizeof line, "| %s | %.2f | %.2f..%.2f | %.1f | %.2e | %.4f | %.1f | %.2f %% |\n", m.value.c_str(),
                      m.frame_ms, m.frame_ms_min, m.frame_ms_max, m.samples_per_ray, m.error.rmse, m.error.max_abs,
                      m.error.psnr_db, 100 * m.error.share_over_1_255);
        md << line;
      }
    if (key == "precision" && !r.precision_note.empty()) md << "\n" << r.precision_note << ".\n";
  }
}

// The 10th and 90th percentiles (v is not empty: rounds and frames are at least 1).
std::pair<double, double> spread(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return {v[v.size() / 10], v[v.size() - 1 - v.size() / 10]};
}

// The cost of each effect and the free check.
void markdown_effects(std::ostream& md, const Report& r) {
  const SweepOptions& o = r.options;
  char line[512];
  md << "\n## Cost of each effect\n\nThe same scene and camera, f = " << number_text(r.base.sampling)
     << ", each effect alone and all together, interleaved " << o.rounds << " rounds x " << o.frames
     << " frames (frame time only: the reference has the scene's own effects).\n\n"
        "| effects | frame ms (median) | min..max | x none |\n|---|---:|---:|---:|\n";
  for (const auto& m : r.effect_rows) {
    std::snprintf(line, sizeof line, "| %s | %.2f | %.2f..%.2f | %.2f |\n", m.value.c_str(), m.frame_ms, m.frame_ms_min,
                  m.frame_ms_max, m.frame_ms / r.effect_rows[0].frame_ms);
    md << line;
  }
  const FreeCheck& f = r.free;
  const auto [w_lo, w_hi] = spread(f.with_code);
  const auto [n_lo, n_hi] = spread(f.without_code);
  md << "\n## Effects not asked for are free\n\nThe unshaded scene rendered by the pipeline specialised with every "
        "effect off, against the ray caster compiled without any effect code (`raycast_noeffects`), interleaved "
     << o.rounds << " rounds x " << o.frames << " frames on the same warm device; and the first pipeline against itself, "
        "which shows the noise.\n\n| pipeline | median ms | 10th..90th percentile |\n|---|---:|---:|\n";
  std::snprintf(line, sizeof line, "| effects specialised off | %.3f | %.3f..%.3f |\n| no effect code at all | %.3f | %.3f..%.3f |\n",
                median(f.with_code), w_lo, w_hi, median(f.without_code), n_lo, n_hi);
  md << line;
  std::snprintf(line, sizeof line,
                "\nRatio of medians: **%.3f** (the same pipeline against itself: %.3f). Both render bit-identical "
                "images (tested: `EffectsNotAskedForChangeNoBitAgainstTheBuildWithoutThem`).\n",
                f.ratio, f.noise_ratio);
  md << line;
}

}  // namespace

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

std::string effects_label(const Effects& e) {
  std::string s;
  if (e.shading) s += "shading";
  if (e.gradient_opacity) s += std::string(s.empty() ? "" : " + ") + "gradient opacity";
  if (e.jitter) s += std::string(s.empty() ? "" : " + ") + "jitter";
  if (e.transfer_2d) s += std::string(s.empty() ? "" : " + ") + "2D transfer function";
  return s.empty() ? "none" : s;
}

void write_reports(const Report& r) {
  const std::string& prefix = r.options.prefix;
  std::ostringstream md;
  markdown_head(md, r);
  markdown_axes(md, r);
  markdown_effects(md, r);
  write_text_file(prefix + ".json", json_text(report_json(r)));
  write_text_file(prefix + ".svg",
                  plot_svg(r.rows, "Error against time: " + std::filesystem::path(r.scene.input).filename().string()));
  write_text_file(prefix + ".md", md.str());
  std::printf("wrote %s.md, %s.json, %s.svg\n", prefix.c_str(), prefix.c_str(), prefix.c_str());
}

}  // namespace sparsecast::app::sweep
