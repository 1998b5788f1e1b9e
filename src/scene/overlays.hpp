#pragma once
// The overlays of a scene (issue 33 item 3): what core/overlay draws, taken from the scene as it
// stands (its camera, tables or channel windows, the spacing's unit) and the settings' image size.
// render (each tile with its offset), movie (each frame's look) and the viewer call the same two
// functions, so their pixels agree.
#include <nlohmann/json.hpp>
#include <string>

#include "core/overlay.hpp"
#include "scene/scene.hpp"

namespace sparsecast {

// The overlays the description turns on (each off where not given).
OverlaySet overlay_set(const OverlaysDesc& desc);

// What draw_overlays needs for the scene drawn at settings.width x settings.height, with `show`.
OverlayInputs overlay_inputs(const Scene& scene, const RenderSettings& settings, const OverlaySet& show);
inline OverlayInputs overlay_inputs(const Scene& scene, const RenderSettings& settings) {
  return overlay_inputs(scene, settings, overlay_set(scene.desc.overlays));
}

// The spacing's unit from a source's metadata (io SlabSource::metadata): OME-Zarr's axes units
// ("units": {"x", "y", "z"}, one unit for all three), NIfTI's "spatial_units"; Unknown otherwise.
LengthUnit spacing_unit_of(const nlohmann::json& source_metadata);
// The same from a brick file's metadata text (its "source_metadata", kept by convert).
LengthUnit spacing_unit_of_scv(const std::string& metadata);

}  // namespace sparsecast
