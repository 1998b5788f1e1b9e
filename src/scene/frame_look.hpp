#pragma once
// One movie frame's look (scene/timeline.hpp FrameLook) put into a loaded scene and its renderer:
// what `movie` does before each frame and what the viewer does when it plays a timeline or writes
// the movie, so both draw the same frames.
#include "core/render_settings.hpp"
#include "scene/scene.hpp"
#include "scene/scene_renderer.hpp"
#include "scene/timeline.hpp"

namespace sparsecast {

// The camera (scene.camera; a streamed volume re-planned for it), the table or the channels'
// windows (their tables as resolve_channels makes them) and the renderer's tables, the clip into
// `settings` (the settings the caller renders with). The caller makes the rays for the camera.
// Returns whether the tables changed.
bool apply_look(Scene& scene, SceneRenderer& gpu, RenderSettings& settings, const FrameLook& look);

}  // namespace sparsecast
