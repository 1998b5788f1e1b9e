#include "core/render_settings.hpp"

#include <cmath>

#include "util/error.hpp"

namespace sparsecast {

EssMode auto_ess_mode(bool cpu_device, bool streamed) {
  return cpu_device && !streamed ? EssMode::Anisotropic : EssMode::Chebyshev;
}

EssMode parse_ess_mode(const std::string& text) {
  if (text == "none") return EssMode::None;
  if (text == "block") return EssMode::Block;
  if (text == "chebyshev") return EssMode::Chebyshev;
  if (text == "anisotropic") return EssMode::Anisotropic;
  throw Error("--ess must be none, block, chebyshev or anisotropic (got '" + text + "')");
}

const char* ess_mode_name(EssMode mode) {
  switch (mode) {
    case EssMode::None: return "none";
    case EssMode::Block: return "block";
    case EssMode::Chebyshev: return "chebyshev";
    case EssMode::Anisotropic: return "anisotropic";
  }
  return "?";
}

Filter parse_filter(const std::string& text) {
  if (text == "exact") return Filter::Exact;
  if (text == "linear") return Filter::Linear;
  throw Error("--filter must be exact, linear or auto (got '" + text + "')");
}

const char* filter_name(Filter filter) { return filter == Filter::Linear ? "linear" : "exact"; }

BlendMode parse_blend_mode(const std::string& text, const std::string& option) {
  if (text == "composite") return BlendMode::Composite;
  if (text == "mip") return BlendMode::Mip;
  if (text == "average") return BlendMode::Average;
  if (text == "additive") return BlendMode::Additive;
  if (text == "minip") return BlendMode::MinIp;
  if (text.rfind("iso", 0) == 0)
    throw Error(option + " " + text + " is not available yet (issue 28): use composite, mip, minip, average or additive");
  throw Error(option + " must be composite, mip, minip, average or additive (got '" + text + "')");
}

const char* blend_mode_name(BlendMode mode) {
  switch (mode) {
    case BlendMode::Composite: return "composite";
    case BlendMode::Mip: return "mip";
    case BlendMode::Average: return "average";
    case BlendMode::Additive: return "additive";
    case BlendMode::MinIp: return "minip";
  }
  return "?";
}

SkipRule skip_rule(BlendMode mode) { return mode == BlendMode::MinIp ? SkipRule::Opaque : SkipRule::Transparent; }

void validate(const RenderSettings& s) {
  if (s.width == 0 || s.height == 0) throw Error("image size must be at least 1x1");
  if (s.width > 16384 || s.height > 16384) throw Error("image size is limited to 16384x16384");
  if (!std::isfinite(s.sampling) || !(s.sampling > 0.0) || s.sampling > 1024.0)
    throw Error("--sampling must be a finite number in (0, 1024]");
  if (!std::isfinite(s.ert_threshold) || !(s.ert_threshold > 0.0) || s.ert_threshold > 1.0)
    throw Error("ERT threshold must be in (0, 1]");
  validate(s.effects);
  validate(s.clip);
  if (s.blend != BlendMode::Composite && (s.effects.shading || s.effects.gradient_opacity || s.effects.transfer_2d))
    throw Error(std::string("--blend ") + blend_mode_name(s.blend) +
                ": shading, gradient opacity and 2D transfer functions apply to --blend composite only");
}

}  // namespace sparsecast
