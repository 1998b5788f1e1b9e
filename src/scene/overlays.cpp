#include "scene/overlays.hpp"

namespace sparsecast {

OverlaySet overlay_set(const OverlaysDesc& d) {
  return {d.scale_bar.value_or(false), d.axes.value_or(false), d.colorbar.value_or(false)};
}

OverlayInputs overlay_inputs(const Scene& scene, const RenderSettings& settings, const OverlaySet& show) {
  OverlayInputs in;
  in.show = show;
  in.camera = scene.camera;
  in.width = settings.width, in.height = settings.height;
  in.unit = scene.unit;
  if (scene.channels.empty()) {
    // One table over the range it covers. A 2D function has no 1D table to show: no bar.
    if (!settings.effects.transfer_2d) in.bars.push_back({scene.tf, scene.lo, scene.hi});
  } else {
    for (const DrawnChannel& c : scene.channels) in.bars.push_back({c.tf, c.window.first, c.window.second});
  }
  return in;
}

LengthUnit spacing_unit_of(const nlohmann::json& m) {
  if (!m.is_object()) return LengthUnit::Unknown;
  if (const auto u = m.find("units"); u != m.end() && u->is_object()) {
    const auto axis = [&](const char* a) {
      const auto v = u->find(a);
      return v != u->end() && v->is_string() ? v->get<std::string>() : std::string();
    };
    const std::string x = axis("x");
    // Mixed units (nm across, µm in z) would need a conversion the spacing did not get: unknown.
    if (x == axis("y") && x == axis("z")) return length_unit_or_unknown(x);
    return LengthUnit::Unknown;
  }
  if (const auto u = m.find("spatial_units"); u != m.end() && u->is_string())
    return length_unit_or_unknown(u->get<std::string>());
  return LengthUnit::Unknown;
}

LengthUnit spacing_unit_of_scv(const std::string& metadata) {
  const nlohmann::json m = nlohmann::json::parse(metadata, nullptr, false);  // no exceptions: unknown
  if (!m.is_object()) return LengthUnit::Unknown;
  const auto s = m.find("source_metadata");
  return s == m.end() ? LengthUnit::Unknown : spacing_unit_of(*s);
}

}  // namespace sparsecast
