#pragma once
// The viewer's state and frame loop (internal to src/view): viewer.cpp has the loop, the engine's
// pumps and the drawing; viewer_input.cpp the window's callbacks, the replay's handlers, keys,
// screenshots and saved scenes.
#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/overlay.hpp"
#include "scene/scene_renderer.hpp"
#include "scene/timeline.hpp"
#include "util/atomic_file.hpp"
#include "view/channel_list.hpp"
#include "view/keyframes.hpp"
#include "view/orbit.hpp"
#include "view/panel.hpp"
#include "view/presenter.hpp"
#include "view/replay.hpp"
#include "view/viewer.hpp"
#include "view/window.hpp"

namespace sparsecast::view {

using Clock = std::chrono::steady_clock;
// The docked panel's width (at most half the window's): the image is drawn right of it.
inline constexpr unsigned kPanelWidth = 320;
inline double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

class Viewer final : public Replay::Handler {
 public:
  Viewer(Scene scene, const ViewOptions& o);
  ~Viewer() override;
  void run();

  // Replay::Handler: the window's callbacks end up in the same functions.
  void drag(int button, double x, double y, int phase) override;
  void wheel(double steps) override;
  void key(const std::string& name) override;
  void tf(const ReplayEvent& e) override;
  void channel(const ReplayEvent& e) override;
  void blend(BlendChoice blend) override;
  void clip(const std::optional<ClipBox>& box) override;
  void camera(const Camera& c) override;
  bool refined() const override;
  void mark(const std::string& name) override;
  void screenshot(const std::string& path) override;
  void save_scene(const std::string& path) override;
  void window(const ReplayEvent& e) override;
  void overlays(const OverlaySet& show) override;
  void keyframes(const ReplayEvent& e) override;
  bool playing() const override { return playback_.has_value(); }

 private:
  // viewer_keyframes.cpp (issue 33): overlays, keyframes, playback, the movie.
  struct SavedLook {  // what playing or writing the timeline changes, put back afterwards
    Camera camera;
    TransferFunction tf;
    std::vector<DrawnChannel> channels;
    Clip clip;
    std::vector<float> lut;
  };
  SavedLook save_look() const;
  void restore_look(const SavedLook& look);
  FrameLook base_look() const;  // the view now, for the tracks no keyframe gives
  OverlayInputs overlays_for(const RenderSettings& s) const;  // at s's size, the orbit's camera
  void add_keyframe(double time);
  void save_timeline(const std::string& path);
  void write_movie(const std::string& path, unsigned frames, double fps);
  void start_playback();
  void step_playback();  // once a frame while playing
  void sync_keyframe_panel();
  // viewer_input.cpp
  void install_callbacks();
  void handle_queued_keys();  // keys pressed in the window, handled between frames (never in a C callback)
  void press(int button, double x, double y, bool shift);
  void move(double x, double y);
  void release() { drag_button_ = -1; }
  void camera_moved();
  // viewer.cpp
  void commit_log();
  bool moving() const {
    return drag_button_ >= 0 || panel_.dragging >= 0 || panel_.editing || seconds_since(last_change_) < 0.3;
  }
  bool idle() const { return refined_ && !moving(); }
  void apply_tf(bool final);
  void flush_tf() {
    if (tf_dirty_) apply_tf(true);
  }
  void apply_settings(bool restart);
  // A channel shown, hidden, recoloured, re-windowed or selected (the panel's list, a replay):
  // the drawn channels, their volumes when the set changed, their tables and maps.
  void apply_channel(const ChannelEdit& edit);
  TfModel& editor() { return channels_ ? channels_->editor() : tf_; }  // the model the TF editor edits
  void restart_stream();
  void frame();
  void apply_panel(const PanelEdits& edits);
  // The docked panel's width in pixels (0: hidden by --no-panel or the h key).
  unsigned panel_width() const;
  void draw_volume(unsigned scale);
  void note_refined();
  void log_frame(double interval_ms, bool moving);
  void log_line(const std::string& line);
  ImageRGBA render_full();
  ViewRays rays_for(const Camera& camera, unsigned width, unsigned height) const;

  Scene scene_;
  ViewOptions opt_;
  Window window_;
  Orbit orbit_;
  TfModel tf_;                            // a single-channel volume's editor
  std::unique_ptr<ChannelList> channels_;  // several channels: every channel's look and editor
  std::unique_ptr<AtomicFile> log_;
  std::unique_ptr<SceneRenderer> gpu_;
  std::unique_ptr<Presenter> presenter_;
  std::optional<Replay> replay_;
  PanelState panel_;
  RenderSettings valid_settings_;   // the last settings that passed validate (restored on a bad edit)
  ImageRGBA image_;                 // the last frame (its storage reused)
  std::vector<float> tf2d_lut_;     // the 2D function's envelope, to return to when it is turned on again
  std::vector<std::string> keys_;   // pressed in the window, not yet handled
  Clock::time_point start_ = Clock::now(), last_change_ = Clock::now() - std::chrono::hours(1);
  Clock::time_point last_present_ = Clock::now(), last_tf_apply_ = Clock::now();
  int drag_button_ = -1;
  double last_x_ = 0, last_y_ = 0;
  bool view_dirty_ = false, image_dirty_ = true, tf_dirty_ = false, refined_ = false, counted_ = false;
  bool table_was_pending_ = false;
  bool complete_ = false;            // the engine had nothing pending at the last frame's count
  unsigned scale_ = 1, shown_scale_ = 0;
  unsigned apron_ = 1;               // the effects' sample apron the engine planned for
  uint64_t frames_ = 0;
  int shots_ = 0;
  bool replay_minimised_ = false;
  bool panel_shown_ = true;          // toggled by h (--no-panel: never shown)    // between a replayed minimise and restore
  int max_side_ = kMaxWindowSide;    // a window side: the cap and the device's maxImageDimension2D
  KeyframeList keyframes_;
  struct Playback {
    Timeline timeline;
    std::vector<std::optional<Camera>> cameras;
    FrameLook base;
    SavedLook saved;
    Clock::time_point start;
  };
  std::optional<Playback> playback_;
};

}  // namespace sparsecast::view
