#include "core/render_settings.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "core/transfer_function.hpp"
#include "shared_types.h"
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

bool parse_opacity_correction(const std::string& text, const std::string& option) {
  if (text == "exact") return false;
  if (text == "table") return true;
  throw Error(option + " must be exact or table, got '" + text + "'");
}

const char* filter_name(Filter filter) { return filter == Filter::Linear ? "linear" : "exact"; }

BlendChoice parse_blend(const std::string& text, const std::string& option) {
  if (text == "composite") return {BlendMode::Composite};
  if (text == "mip") return {BlendMode::Mip};
  if (text == "average") return {BlendMode::Average};
  if (text == "additive") return {BlendMode::Additive};
  if (text == "minip") return {BlendMode::MinIp};
  if (text.rfind("iso", 0) == 0) {
    const std::string number = text.size() > 4 && text[3] == ':' ? text.substr(4) : "";
    double v = 0;
    const auto [end, ec] = std::from_chars(number.data(), number.data() + number.size(), v);
    if (number.empty() || ec != std::errc() || end != number.data() + number.size() || !std::isfinite(v))
      throw Error(option + " " + text + ": iso needs a finite value in the data's units, e.g. iso:120");
    return {BlendMode::Iso, v};
  }
  throw Error(option + " must be composite, mip, minip, average, additive or iso:VALUE (got '" + text + "')");
}

std::string blend_text(BlendChoice blend) {
  if (blend.mode != BlendMode::Iso) return blend_mode_name(blend.mode);
  char buffer[64];
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, blend.iso_value);  // shortest round trip
  return "iso:" + std::string(buffer, ec == std::errc() ? end : buffer);
}

const char* blend_mode_name(BlendMode mode) {
  switch (mode) {
    case BlendMode::Composite: return "composite";
    case BlendMode::Mip: return "mip";
    case BlendMode::Average: return "average";
    case BlendMode::Additive: return "additive";
    case BlendMode::MinIp: return "minip";
    case BlendMode::Iso: return "iso";
  }
  return "?";
}

void set_blend(RenderSettings& s, BlendChoice blend) {
  if (blend.mode == BlendMode::Iso) s.effects.shading = true;
  else if (s.blend == BlendMode::Iso && blend.mode != BlendMode::Composite) s.effects.shading = false;
  s.blend = blend.mode;
  s.iso_value = blend.iso_value;
}

double iso_table_position(double value, const ValueMapping& m) {
  // hi > lo (make_value_mapping widens a constant range), so the factor is finite; a value far
  // outside the range gives a position far outside [0, N - 1], which the comparisons and
  // skip_rule's clamp handle as "every sample below" or "every sample at or above".
  return (value - m.lo) * (double(shader::kLutSize) - 1.0) / (m.hi - m.lo);
}

SkipRule skip_rule(const RenderSettings& s, const ValueMapping& mapping) {
  if (s.blend == BlendMode::MinIp) return {SkipRule::Kind::Opaque};
  if (s.blend != BlendMode::Iso) return {SkipRule::Kind::Transparent};
  const double iso_position = iso_table_position(s.iso_value, mapping);
  // floor(position) - 1, clamped to the table: one entry of margin below V's entry.
  const double first = std::clamp(std::floor(iso_position) - 1.0, 0.0, double(shader::kLutSize) - 1.0);
  return {SkipRule::Kind::AtLeast, uint32_t(first)};
}

void validate(const RenderSettings& s) {
  if (s.opacity_table && s.blend != BlendMode::Composite)
    throw Error("--opacity-correction table is for --blend composite (the other modes correct no opacity)");
  if (s.width == 0 || s.height == 0) throw Error("image size must be at least 1x1");
  if (s.width > 16384 || s.height > 16384) throw Error("image size is limited to 16384x16384");
  if (!std::isfinite(s.sampling) || !(s.sampling > 0.0) || s.sampling > 1024.0)
    throw Error("--sampling must be a finite number in (0, 1024]");
  if (!std::isfinite(s.ert_threshold) || !(s.ert_threshold > 0.0) || s.ert_threshold > 1.0)
    throw Error("ERT threshold must be in (0, 1]");
  validate(s.effects);
  validate(s.clip);
  if (!std::isfinite(s.iso_value)) throw Error("the iso value must be a finite number");
  if (s.blend == BlendMode::Iso && (s.effects.gradient_opacity || s.effects.transfer_2d))
    throw Error("--blend iso draws a shaded surface: gradient opacity and 2D transfer functions apply to --blend composite only");
  if (s.blend != BlendMode::Composite && s.blend != BlendMode::Iso &&
      (s.effects.shading || s.effects.gradient_opacity || s.effects.transfer_2d))
    throw Error(std::string("--blend ") + blend_mode_name(s.blend) +
                ": shading, gradient opacity and 2D transfer functions apply to --blend composite only");
}

}  // namespace sparsecast
