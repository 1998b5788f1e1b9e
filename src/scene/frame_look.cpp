#include "scene/frame_look.hpp"

namespace sparsecast {

bool apply_look(Scene& scene, SceneRenderer& gpu, RenderSettings& settings, const FrameLook& look) {
  scene.camera = look.camera;
  if (look.tf && scene.channels.empty()) scene.tf = *look.tf;
  for (const auto& [index, window] : look.windows)
    for (DrawnChannel& c : scene.channels)
      if (c.index == index) {
        // A window's table, as resolve_channels makes it from colour, window and gamma.
        c.window = window;
        c.tf = TransferFunction::window({c.color.x, c.color.y, c.color.z}, window.first, window.second, c.gamma);
      }
  if (look.clip) {
    validate(*look.clip, "the timeline's clip");
    settings.clip = *look.clip;
  }
  const std::vector<float> before = scene.lut;
  if (!settings.effects.transfer_2d) build_tables(scene);
  const bool table_changed = scene.lut != before;
  if (table_changed) gpu.set_table(scene.lut);
  gpu.set_view(scene.camera);
  return table_changed;
}

}  // namespace sparsecast
