#pragma once
// The sweep's measurements and the reports written from them (PREFIX.json, PREFIX.md,
// PREFIX.svg): shared by cmd_sweep.cpp, which measures, and sweep_report.cpp, which writes.
#include <string>
#include <vector>

#include "core/effects.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "scene/scene.hpp"

namespace sparsecast::app::sweep {

struct SweepOptions {
  std::string scene_file, prefix, samplings = "0.25,0.5,1,2,4,8";
  unsigned frames = 5, levels = 3, rounds = 7;
  double reference_sampling = 8.0;
  bool force = false;
};

// One row of a table: a swept parameter's value, its frame time and, for the axes (not the
// effects), its error against the reference.
struct Measured {
  std::string parameter, value;
  double frame_ms = 0, frame_ms_min = 0, frame_ms_max = 0, samples_per_ray = 0;
  bool has_error = false;
  bool baseline = false;  // the scene's own settings (the point every curve passes through)
  ImageError error;
  std::string note;
};

// The free check's frame times, interleaved on the same warm device: the unshaded scene's
// pipeline (every effect specialised off), the ray caster compiled without effect code, and
// the first pipeline once more (the noise).
struct FreeCheck {
  std::vector<double> with_code, without_code, again;
  double ratio = 0;        // median(with_code) / median(without_code)
  double noise_ratio = 0;  // median(with_code) / median(again)
};

// Everything the reports show.
struct Report {
  const SweepOptions& options;
  const Scene& scene;
  std::string device;
  RenderSettings base;  // the scene's settings with the device's choices made
  unsigned block = 0;
  double reference_s = 0, reference_spr = 0;  // the oracle's seconds and samples per pixel
  std::vector<Measured> rows;                 // sampling, block, filter, level, precision
  std::string precision_note;                 // why no lower precision was tried (or empty)
  std::vector<Measured> effect_rows;          // none, each effect alone, all
  FreeCheck free;
};

std::string number_text(double v);  // %g
std::string effects_label(const Effects& e);

// Writes PREFIX.json, PREFIX.svg and PREFIX.md (each through a temporary and a rename).
void write_reports(const Report& r);

}  // namespace sparsecast::app::sweep
