#include "view/panel.hpp"

#include <imgui.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace sparsecast::view {
namespace {

ImU32 rgb(const std::array<double, 3>& c, float a = 1.0f) {
  return ImGui::ColorConvertFloat4ToU32(ImVec4(float(c[0]), float(c[1]), float(c[2]), a));
}

std::string mib(uint64_t bytes) {
  char text[32];
  std::snprintf(text, sizeof text, "%.1f MiB", double(bytes) / (1024.0 * 1024.0));
  return text;
}

// The opacity curve over the histogram, the colour bar under it; points dragged with the left
// button, added by a double click, removed by a right click.
void tf_editor(PanelState& s, PanelEdits& edits) {
  TfModel& tf = *s.tf;
  const double lo = tf.range_lo(), hi = tf.range_hi();
  const ImVec2 size(ImGui::GetContentRegionAvail().x, 120.0f);
  const ImVec2 p0 = ImGui::GetCursorScreenPos();
  ImGui::InvisibleButton("tf_canvas", ImVec2(size.x, size.y + 14), ImGuiButtonFlags_MouseButtonLeft | ImGuiButtonFlags_MouseButtonRight);
  ImDrawList* draw = ImGui::GetWindowDrawList();
  draw->AddRectFilled(p0, ImVec2(p0.x + size.x, p0.y + size.y), IM_COL32(25, 25, 30, 255));
  const size_t bins = s.histogram.size();
  for (size_t b = 0; b < bins; ++b) {
    const float x0 = p0.x + size.x * float(b) / float(bins), x1 = p0.x + size.x * float(b + 1) / float(bins);
    const float h = size.y * float(s.histogram[b]);
    draw->AddRectFilled(ImVec2(x0, p0.y + size.y - h), ImVec2(x1, p0.y + size.y), IM_COL32(90, 90, 100, 255));
  }
  auto to_x = [&](double v) { return p0.x + float((v - lo) / (hi - lo)) * size.x; };
  auto to_y = [&](double a) { return p0.y + size.y - float(a) * size.y; };
  auto from_x = [&](float x) { return lo + double(x - p0.x) / size.x * (hi - lo); };
  auto from_y = [&](float y) { return double(p0.y + size.y - y) / size.y; };
  // Colour bar: one strip per pixel column would be many quads; 64 segments are smooth enough.
  for (int k = 0; k < 64; ++k) {
    const double v0 = lo + (hi - lo) * k / 64.0, v1 = lo + (hi - lo) * (k + 1) / 64.0;
    const ImU32 c0 = rgb(tf.colour_at(v0)), c1 = rgb(tf.colour_at(v1));
    draw->AddRectFilledMultiColor(ImVec2(to_x(v0), p0.y + size.y + 2), ImVec2(to_x(v1), p0.y + size.y + 14), c0, c1, c1, c0);
  }
  const auto& pts = tf.points();
  for (size_t i = 0; i + 1 < pts.size(); ++i)
    draw->AddLine(ImVec2(to_x(pts[i].value), to_y(pts[i].alpha)), ImVec2(to_x(pts[i + 1].value), to_y(pts[i + 1].alpha)),
                  IM_COL32(255, 255, 255, 255), 2.0f);
  const ImVec2 mouse = ImGui::GetIO().MousePos;
  int hovered = -1;
  for (size_t i = 0; i < pts.size(); ++i) {
    const float dx = mouse.x - to_x(pts[i].value), dy = mouse.y - to_y(pts[i].alpha);
    if (dx * dx + dy * dy < 49.0f) hovered = int(i);
  }
  for (size_t i = 0; i < pts.size(); ++i)
    draw->AddCircleFilled(ImVec2(to_x(pts[i].value), to_y(pts[i].alpha)), 5.0f,
                          int(i) == hovered || int(i) == s.dragging ? IM_COL32(255, 200, 0, 255) : rgb(tf.colour_at(pts[i].value)));
  if (ImGui::IsItemHovered() && ImGui::IsMouseClicked(ImGuiMouseButton_Left) && hovered >= 0) s.dragging = hovered;
  if (s.dragging >= 0) {
    if (ImGui::IsMouseDown(ImGuiMouseButton_Left)) {
      tf.move(size_t(s.dragging), std::clamp(from_x(mouse.x), lo, hi), from_y(mouse.y));
      edits.tf = true;
    } else {
      s.dragging = -1;
      edits.tf_released = true;
    }
  }
  if (ImGui::IsItemHovered() && ImGui::IsMouseDoubleClicked(ImGuiMouseButton_Left) && hovered < 0) {
    tf.add(std::clamp(from_x(mouse.x), lo, hi), std::clamp(from_y(mouse.y), 0.0, 1.0));
    edits.tf_released = true;
  }
  if (ImGui::IsItemHovered() && ImGui::IsMouseClicked(ImGuiMouseButton_Right) && hovered >= 0 && tf.remove(size_t(hovered))) {
    s.dragging = -1;  // the indexes after the removed point moved down
    edits.tf_released = true;
  }
  ImGui::TextDisabled("drag points; double-click adds, right-click removes");
}

// The channels: per row visible, colour and name (a click on the name selects the channel whose
// table the editor below edits); under them the selected channel's window and gamma, or, once its
// table was edited, the way back to colour x window x gamma.
void channel_list(PanelState& s, PanelEdits& edits) {
  const ChannelList& list = *s.channels;
  for (size_t k = 0; k < list.size(); ++k) {
    const ViewChannel& c = list.at(k);
    const int index = int(k);
    ImGui::PushID(index);
    bool visible = c.visible;
    if (ImGui::Checkbox("##visible", &visible)) edits.channel = ChannelEdit{.index = index, .visible = visible};
    ImGui::SameLine();
    float rgb[3] = {float(c.look.color.x), float(c.look.color.y), float(c.look.color.z)};
    if (ImGui::ColorEdit3("##colour", rgb, ImGuiColorEditFlags_NoInputs | ImGuiColorEditFlags_NoLabel))
      edits.channel = ChannelEdit{.index = index, .color = Vec3{rgb[0], rgb[1], rgb[2]}};
    ImGui::SameLine();
    if (ImGui::Selectable(c.look.label.c_str(), list.selected() == k)) edits.channel = ChannelEdit{.index = index, .select = true};
    ImGui::PopID();
  }
  const int selected = int(list.selected());
  const ViewChannel& c = list.at(list.selected());
  if (c.edited_table) {
    ImGui::TextWrapped("%s: its table is the editor's below", c.look.label.c_str());
    if (ImGui::Button("back to colour x window")) edits.channel = ChannelEdit{.index = selected, .back_to_window = true};
    return;
  }
  const double lo = s.tf->range_lo(), hi = s.tf->range_hi();
  float w[2] = {float(c.look.window.first), float(c.look.window.second)};
  if (ImGui::DragFloat2("window", w, float((hi - lo) / 500.0), float(lo), float(hi)) && w[0] < w[1])
    edits.channel = ChannelEdit{.index = selected, .window = std::pair{double(w[0]), double(w[1])}};
  float gamma = float(c.look.gamma);
  if (ImGui::SliderFloat("gamma", &gamma, 0.1f, 10.0f, "%.2f", ImGuiSliderFlags_Logarithmic) && gamma > 0)
    edits.channel = ChannelEdit{.index = selected, .gamma = double(gamma)};
}

// The blend mode and the clip box (world units, [0, extent] per axis); the scene's clip planes
// are kept and counted.
void blend_and_clip(PanelState& s, PanelEdits& edits) {
  RenderSettings& rs = *s.settings;
  static const BlendMode modes[] = {BlendMode::Composite, BlendMode::Mip, BlendMode::MinIp, BlendMode::Average,
                                    BlendMode::Additive, BlendMode::Iso};
  const double lo = s.tf->range_lo(), hi = s.tf->range_hi();
  if (ImGui::BeginCombo("blend", blend_mode_name(rs.blend))) {
    for (BlendMode m : modes)
      if (ImGui::Selectable(blend_mode_name(m), m == rs.blend)) {
        // Iso starts half way up the table's range, the first time it is chosen.
        const double iso = rs.blend == BlendMode::Iso || rs.iso_value != 0.0 ? rs.iso_value : 0.5 * (lo + hi);
        set_blend(rs, {m, iso});
        edits.settings = true;
      }
    ImGui::EndCombo();
  }
  if (rs.blend == BlendMode::Iso) {  // the surface's value, over the table's range
    float iso = float(rs.iso_value);
    if (ImGui::SliderFloat("iso value", &iso, float(lo), float(hi), "%.4g")) {
      rs.iso_value = double(iso);
      edits.settings = true;
    }
  }
  bool box = rs.clip.box.has_value();
  if (ImGui::Checkbox("clip box", &box)) {
    if (box) rs.clip.box = ClipBox{{{0, s.extent.x}, {0, s.extent.y}, {0, s.extent.z}}};
    else rs.clip.box.reset();
    edits.settings = true;
  }
  if (rs.clip.box) {
    static const char* axes[] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
      auto& range = (*rs.clip.box)[a];
      float lo = float(range[0]), hi = float(range[1]);
      const float top = float(s.extent[a]);
      if (ImGui::DragFloatRange2(axes[a], &lo, &hi, top / 200.0f, 0.0f, top, "%.1f", "%.1f") && lo < hi)
        range = {double(lo), double(hi)}, edits.settings = true;
    }
  }
  if (!rs.clip.planes.empty()) ImGui::TextDisabled("%zu clip plane(s) from the scene", rs.clip.planes.size());
}

}  // namespace

// The keyframes (issue 33): each one's time (edited in place) and a remove button; add one from
// the view, play the timeline, save it (movie --timeline reads it), write the movie.
static void keyframe_panel(PanelState& s, PanelEdits& edits) {
  for (size_t i = 0; i < s.key_times.size(); ++i) {
    ImGui::PushID(int(i));
    float t = float(s.key_times[i]);
    ImGui::SetNextItemWidth(120);
    if (ImGui::InputFloat("s", &t, 0.1f, 1.0f, "%.2f", ImGuiInputTextFlags_EnterReturnsTrue))
      edits.key_moved = int(i), edits.key_time = t;
    ImGui::SameLine();
    if (ImGui::Button("remove")) edits.key_remove = int(i);
    ImGui::PopID();
  }
  if (ImGui::Button("add keyframe")) edits.key_add = true;
  ImGui::SameLine();
  if (ImGui::Button(s.playing ? "playing" : "play") && !s.playing) edits.play = true;
  ImGui::InputText("timeline", s.timeline_path, sizeof s.timeline_path);
  if (ImGui::Button("save timeline")) edits.save_timeline = true;
  ImGui::InputText("movie", s.movie_path, sizeof s.movie_path);
  ImGui::InputInt("frames (0: fps x span)", &s.movie_frames);
  ImGui::InputInt("fps", &s.movie_fps);
  s.movie_frames = std::clamp(s.movie_frames, 0, 100000);
  s.movie_fps = std::clamp(s.movie_fps, 1, 240);
  if (ImGui::Button("write movie")) edits.write_movie = true;
}

PanelEdits draw_panel(PanelState& s, float width, float height) {
  PanelEdits edits;
  RenderSettings& rs = *s.settings;
  // Docked: beside the image, never over it (the viewer draws the image right of `width`).
  ImGui::SetNextWindowPos(ImVec2(0, 0), ImGuiCond_Always);
  ImGui::SetNextWindowSize(ImVec2(width, height), ImGuiCond_Always);
  ImGui::Begin("sparsecast", nullptr, ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoResize | ImGuiWindowFlags_NoCollapse);
  const LiveFigures& f = s.live;
  ImGui::Text("%s", f.volume.c_str());
  ImGui::TextDisabled("%s", f.device.c_str());
  ImGui::Text("frame %.1f ms (%.1f fps), ray cast %.1f ms", f.frame_ms, f.fps, f.render_ms);
  ImGui::Text("%ux%u%s%s", f.width, f.height, f.scale > 1 ? " (interaction: reduced resolution)" : "",
              f.refined ? ", refined" : "");
  if (f.samples_per_ray >= 0) ImGui::Text("samples per ray %.1f", f.samples_per_ray);
  if (f.sparse) {
    const StreamProgress& p = f.progress;
    ImGui::Separator();
    ImGui::Text("level %u%s", f.level, p.has_stand_in ? (" + stand-in level " + std::to_string(p.stand_in_level)).c_str() : "");
    ImGui::Text("bricks: %llu needed, %llu resident, %llu pending, %llu missing", (unsigned long long)f.bricks_needed,
                (unsigned long long)p.bricks_resident, (unsigned long long)p.bricks_pending,
                (unsigned long long)(f.bricks_needed > p.bricks_resident ? f.bricks_needed - p.bricks_resident : 0));
    const float share = p.bricks_planned ? float(p.bricks_resident) / float(p.bricks_planned) : 1.0f;
    ImGui::ProgressBar(share, ImVec2(-1, 0), p.complete() ? "streamed" : "streaming");
    ImGui::Text("resident %s of budget %s", mib(f.bytes_resident).c_str(), mib(f.budget_bytes).c_str());
    ImGui::Text("dense %s: resident is %.1f %%", mib(f.bytes_dense).c_str(),
                f.bytes_dense ? 100.0 * double(f.bytes_resident) / double(f.bytes_dense) : 0.0);
    const uint64_t blocks = p.blocks_fine + p.blocks_coarse;
    ImGui::Text("blocks drawn fine %.1f %%, coarse %.1f %%", blocks ? 100.0 * p.blocks_fine / blocks : 0.0,
                blocks ? 100.0 * p.blocks_coarse / blocks : 0.0);
    if (p.table_pending) ImGui::TextColored(ImVec4(1, 0.8f, 0.2f, 1), "new table: its stand-in is streaming");
  }
  if (s.channels && ImGui::CollapsingHeader("Channels", ImGuiTreeNodeFlags_DefaultOpen)) channel_list(s, edits);
  const std::string tf_title =
      s.channels ? "Transfer function: " + s.channels->at(s.channels->selected()).look.label + "###tf" : "Transfer function###tf";
  if (ImGui::CollapsingHeader(tf_title.c_str(), ImGuiTreeNodeFlags_DefaultOpen)) {
    if (s.has_tf2d && rs.effects.transfer_2d) {
      ImGui::TextWrapped("A 2D transfer function is drawn: turn it off under Effects to edit the 1D one.");
    } else {
      tf_editor(s, edits);
      TfModel& tf = *s.tf;
      if (ImGui::BeginCombo("colour map", tf.colormap_name().c_str())) {
        for (const std::string& name : colormap_names())
          if (ImGui::Selectable(name.c_str(), name == tf.colormap_name())) {
            tf.set_colormap(name);
            edits.tf_released = true;
          }
        ImGui::EndCombo();
      }
      float w[2] = {float(tf.window_lo()), float(tf.window_hi())};
      const float speed = float((tf.range_hi() - tf.range_lo()) / 500.0);
      if (ImGui::DragFloat2("colour window", w, speed, float(tf.range_lo()), float(tf.range_hi())) && w[0] < w[1]) {
        tf.set_window(w[0], w[1]);
        edits.tf = true;
      }
      if (ImGui::IsItemDeactivatedAfterEdit()) edits.tf_released = true;
    }
  }
  if (ImGui::CollapsingHeader("Blend and clip", ImGuiTreeNodeFlags_DefaultOpen)) blend_and_clip(s, edits);
  if (ImGui::CollapsingHeader("Quality", ImGuiTreeNodeFlags_DefaultOpen)) {
    int ess = int(rs.ess);
    const char* modes[] = {"none", "block", "chebyshev", "anisotropic"};
    if (ImGui::Combo("skipping", &ess, modes, 4)) {
      if (s.sparse && ess == 0) s.message = "a sparse volume needs skipping (block, chebyshev or anisotropic)";
      else rs.ess = EssMode(ess), edits.settings = true;
    }
    int filter = int(rs.filter);
    const char* filters[] = {"exact", "linear"};
    if (ImGui::Combo("filter", &filter, filters, 2)) rs.filter = Filter(filter), edits.settings = true;
    float sampling = float(rs.sampling);
    if (ImGui::SliderFloat("sampling", &sampling, 0.25f, 4.0f, "%.2f")) rs.sampling = sampling, edits.settings = true;
    edits.settings |= ImGui::Checkbox("early ray termination", &rs.early_ray_termination);
    float ert = float(rs.ert_threshold);
    if (ImGui::SliderFloat("ERT threshold", &ert, 0.5f, 1.0f, "%.3f")) rs.ert_threshold = ert, edits.settings = true;
  }
  if (ImGui::CollapsingHeader("Effects")) {
    Effects& e = rs.effects;
    edits.settings |= ImGui::Checkbox("shading", &e.shading);
    if (e.shading) {
      float a = float(e.ambient), d = float(e.diffuse), sp = float(e.specular), sh = float(e.shininess);
      if (ImGui::SliderFloat("ambient", &a, 0, 1)) e.ambient = a, edits.settings = true;
      if (ImGui::SliderFloat("diffuse", &d, 0, 1)) e.diffuse = d, edits.settings = true;
      if (ImGui::SliderFloat("specular", &sp, 0, 1)) e.specular = sp, edits.settings = true;
      if (ImGui::SliderFloat("shininess", &sh, 1, 128)) e.shininess = sh, edits.settings = true;
    }
    if (ImGui::Checkbox("gradient opacity", &e.gradient_opacity)) {
      if (e.gradient_opacity && e.gradient_points.empty()) {
        // A soft start: no opacity in flat regions, full at a tenth of the value range per voxel.
        const double m = (s.tf->range_hi() - s.tf->range_lo()) * 0.1;
        e.gradient_points = {{0.0, 0.0}, {m, 1.0}};
      }
      edits.settings = true;
    }
    if (ImGui::Checkbox("jitter", &e.jitter)) edits.settings = true;
    if (s.has_tf2d && ImGui::Checkbox("2D transfer function", &e.transfer_2d)) edits.tf_released = edits.settings = true;
  }
  if (s.sparse && ImGui::CollapsingHeader("Residency")) {
    float budget = float(s.budget_mib);
    ImGui::InputFloat("budget (MiB)", &budget, 16, 256, "%.0f");
    if (budget > 0) s.budget_mib = budget;
    if (ImGui::Button("apply budget")) edits.budget = true;
  }
  if (ImGui::CollapsingHeader("Overlays")) {
    edits.overlays |= ImGui::Checkbox("scale bar", &s.overlays.scale_bar);
    edits.overlays |= ImGui::Checkbox("axes", &s.overlays.axes);
    edits.overlays |= ImGui::Checkbox("colour bar", &s.overlays.colorbar);
  }
  if (ImGui::CollapsingHeader("Keyframes")) keyframe_panel(s, edits);
  ImGui::Separator();
  if (ImGui::Button("reset view")) edits.reset = true;
  ImGui::SameLine();
  if (ImGui::Button("screenshot")) edits.screenshot = true;
  ImGui::SameLine();
  if (ImGui::Button("save scene")) edits.save_scene = true;
  ImGui::TextDisabled("drag: rotate, right: zoom, middle/shift: pan, wheel: zoom");
  ImGui::TextDisabled("x y z / X Y Z: axis views, r: reset, h: hide this panel, p: screenshot, s: save scene, q: quit");
  if (!s.message.empty()) ImGui::TextWrapped("%s", s.message.c_str());
  s.editing = ImGui::IsAnyItemActive();
  ImGui::End();
  return edits;
}

}  // namespace sparsecast::view
