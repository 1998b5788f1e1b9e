#pragma once
#include <string>

#include "app/render_setup.hpp"

namespace sparsecast::app {

// A scene file (docs/scenes.md): JSON with volume, transfer_function, camera, image, quality,
// residency and effects. Returns `options` with every value that the scene sets and that the
// command line did not give explicitly (options.cli counts what it was given). Paths in the scene
// are relative to the scene file's folder. Unknown keys and wrong types are one-line errors
// naming the key.
SceneOptions merge_scene_file(const SceneOptions& options);

// Effects from a scene's "effects" object; `where` names it in errors.
Effects parse_effects_json(const nlohmann::json& effects, const std::string& where);

// A 2D transfer function {"rows": [{"gradient": G, "points": [[v, r, g, b, a], ...]}, ...]} into
// `effects` (scene key effects.transfer_2d, or the file of --tf2d).
void parse_transfer_2d_json(const nlohmann::json& value, const std::string& where, Effects& effects);

// The effects in the scene file's form (parse_effects_json reads it back), for --stats and reports.
nlohmann::json effects_json(const Effects& effects);

// The scene as a scene file that `render --scene` (merge_scene_file + load_scene) reads back into
// the same Scene: the volume's path (absolute) and how it was described, the value range, the
// transfer function's points (or the 2D function in effects), the camera, image size, quality,
// residency and effects, every number in full precision. What the viewer saves.
nlohmann::json scene_json(const Scene& scene);

}  // namespace sparsecast::app
