// The viewer's overlays and keyframes (issue 33 items 3 and 4): overlays drawn into each frame by
// core/overlay as render draws them; keyframes added from the view, removed and moved in time
// (KeyframeList), played back, saved as the timeline `movie --timeline` reads, and the movie
// written through the movie command's pieces (scene/frame_look apply_look, timeline_look,
// app/movie_output's MovieOutput), so its frames are the ones `movie` draws from the saved file.
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "app/movie_output.hpp"
#include "app/report.hpp"
#include "scene/frame_look.hpp"
#include "scene/overlays.hpp"
#include "util/error.hpp"
#include "util/progress.hpp"
#include "view/viewer_impl.hpp"

namespace sparsecast::view {

OverlayInputs Viewer::overlays_for(const RenderSettings& s) const {
  OverlayInputs in = overlay_inputs(scene_, s);
  in.camera = orbit_.camera();
  return in;
}

void Viewer::overlays(const OverlaySet& show) {
  scene_.desc.overlays.scale_bar = show.scale_bar;  // what a saved scene repeats
  scene_.desc.overlays.axes = show.axes;
  scene_.desc.overlays.colorbar = show.colorbar;
  panel_.overlays = show;
  image_dirty_ = true;
  refined_ = counted_ = false;
}

Viewer::SavedLook Viewer::save_look() const {
  return {orbit_.camera(), scene_.tf, scene_.channels, scene_.settings.clip, scene_.lut};
}

void Viewer::restore_look(const SavedLook& l) {
  orbit_.set_camera(l.camera);
  scene_.camera = l.camera;
  scene_.tf = l.tf;
  scene_.channels = l.channels;
  scene_.settings.clip = l.clip;
  valid_settings_.clip = l.clip;
  if (scene_.lut != l.lut) {
    scene_.lut = l.lut;
    gpu_->set_table(scene_.lut);
  }
  camera_moved();
}

FrameLook Viewer::base_look() const {
  FrameLook base;
  base.camera = orbit_.camera();
  if (scene_.channels.empty()) base.tf = scene_.tf;
  base.clip = scene_.settings.clip;
  return base;
}

void Viewer::sync_keyframe_panel() {
  panel_.key_times.clear();
  for (const Keyframe& k : keyframes_.keys()) panel_.key_times.push_back(k.time);
  panel_.playing = playback_.has_value();
}

// The view now: the orbit's camera, the one table (not with a 2D function, which replaces it) or
// the drawn channels' windows, the clip.
void Viewer::add_keyframe(double time) {
  flush_tf();
  std::optional<TransferFunction> table;
  std::vector<std::pair<uint32_t, std::pair<double, double>>> windows;
  if (!channels_) {
    if (!scene_.settings.effects.transfer_2d) table = scene_.tf;
  } else {
    for (const DrawnChannel& c : scene_.channels) windows.push_back({c.index, c.window});
  }
  const size_t i = keyframes_.add(
      keyframe_of(time < 0 ? keyframes_.next_time() : time, orbit_.camera(), table, windows, scene_.settings.clip));
  sync_keyframe_panel();
  std::printf("keyframe %zu at %.3f s (%zu keyframes)\n", i, keyframes_.keys()[i].time, keyframes_.keys().size());
  std::fflush(stdout);
}

void Viewer::save_timeline(const std::string& path) {
  app::write_text_file(path, keyframes_.json_text());
  std::printf("timeline %s (%zu keyframes)\n", path.c_str(), keyframes_.keys().size());
  std::fflush(stdout);
}

void Viewer::start_playback() {
  const Timeline tl = keyframes_.timeline();
  Playback p{tl, keyframe_cameras(tl, scene_.desc.camera, scene_.info, scene_.settings), base_look(), save_look(),
             Clock::now()};
  playback_ = std::move(p);
  sync_keyframe_panel();
}

void Viewer::step_playback() {
  if (!playback_) return;
  const Timeline& tl = playback_->timeline;
  const double t = tl.keys.front().time + seconds_since(playback_->start);
  if (t > tl.keys.back().time) {  // done: back to the view it started from
    const SavedLook saved = playback_->saved;
    playback_.reset();
    restore_look(saved);
    sync_keyframe_panel();
    std::printf("played %.3f s\n", tl.duration());
    std::fflush(stdout);
    return;
  }
  const FrameLook look = timeline_look(tl, playback_->cameras, t, playback_->base);
  apply_look(scene_, *gpu_, scene_.settings, look);
  orbit_.set_camera(look.camera);
  camera_moved();
}

// The movie of the keyframes at the image area's size, frame by frame as `movie` draws it: each
// frame's look applied, a streamed volume's needed bricks all resident, the overlays, the frame
// queued to the writer's thread. The viewer waits (the panel's line and stderr's progress say how
// far), then returns to the view it had.
void Viewer::write_movie(const std::string& path, unsigned frames, double fps) {
  flush_tf();
  const Timeline tl = keyframes_.timeline();
  RenderSettings s = scene_.settings;
  s.width = presenter_->area_width(), s.height = presenter_->height();
  const double span = std::floor(tl.duration() * fps + 0.5) + 1;
  const unsigned n = frames ? frames : unsigned(std::min(span, 1e5));
  if (app::is_png_pattern(path)) {
    app::check_png_pattern(path);
    const std::filesystem::path folder = std::filesystem::path(path).parent_path();
    if (!folder.empty() && !std::filesystem::is_directory(folder))
      throw Error("PNG sequence: folder '" + folder.string() + "' does not exist");
  }
  app::MovieOutput out(path, VideoOptions{s.width, s.height, unsigned(std::lround(fps)), false, -1});
  const std::vector<std::optional<Camera>> cameras = keyframe_cameras(tl, scene_.desc.camera, scene_.info, scene_.settings);
  const FrameLook base = base_look();
  const SavedLook saved = save_look();
  ProgressLine progress("movie", double(n), {.tenths = true, .delay_s = 1.0, .unit = "frames", .rate_scale = 1.0,
                                             .rate_unit = "frames/s"});
  try {
    for (unsigned k = 0; k < n; ++k) {
      apply_look(scene_, *gpu_, s, timeline_look(tl, cameras, frame_time(tl, k, n), base));
      if (gpu_->streams()) gpu_->stream->finish();  // full quality, as `movie` without --progressive
      ImageRGBA image = gpu_->renderer.render(rays_for(scene_.camera, s.width, s.height), s);
      draw_overlays(image, 0, 0, [&] {
        OverlayInputs in = overlay_inputs(scene_, s);
        in.camera = scene_.camera;
        return in;
      }());
      out.push(std::move(image));
      progress.update(k + 1, n);
    }
    out.finish();
    progress.finish();
  } catch (...) {
    restore_look(saved);
    throw;
  }
  restore_look(saved);
  panel_.message = "wrote " + path + ": " + std::to_string(n) + " frames " + std::to_string(s.width) + "x" +
                   std::to_string(s.height);
  std::printf("movie %s (%u frames %ux%u)\n", path.c_str(), n, s.width, s.height);
  std::fflush(stdout);
}

void Viewer::keyframes(const ReplayEvent& e) {
  using K = ReplayEvent::Kind;
  try {
    if (e.kind == K::Keyframe) {
      if (e.key == "add") add_keyframe(e.time);
      else if (e.key == "remove") keyframes_.remove(size_t(e.index));
      else keyframes_.set_time(size_t(e.index), e.time);
      sync_keyframe_panel();
    } else if (e.kind == K::SaveTimeline) {
      save_timeline(e.text);
    } else if (e.kind == K::WriteMovie) {
      write_movie(e.text, unsigned(e.index), e.fps);
    } else if (e.kind == K::Play) {
      start_playback();
    }
  } catch (const Error& err) {  // refused or not written: said, not fatal (as a screenshot)
    panel_.message = err.what();
    std::fprintf(stderr, "sparsecast: warning: %s\n", err.what());
  }
}

}  // namespace sparsecast::view
