#pragma once
// `sparsecast view --replay EVENTS.json`: timed input for tests and benchmarks, played through
// the same handlers as the mouse and the keyboard (docs/viewer.md has the format).
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/clip.hpp"
#include "core/overlay.hpp"
#include "core/render_settings.hpp"
#include "view/tf_model.hpp"

namespace sparsecast::view {

struct ReplayEvent {
  enum class Kind { Drag, Wheel, Key, Tf, Channel, Blend, Clip, Camera, WaitRefined, WaitFile, Mark, Screenshot, SaveScene, Resize, Minimise, Restore, Close,
                    Overlays, Keyframe, SaveTimeline, WriteMovie, Play };
  Kind kind = Kind::Mark;
  double after = 0;     // seconds after the previous event ended
  double duration = 0;  // drag: seconds from `from` to `to`; mark: seconds held; waits: time-out
  int button = 0;       // drag: 0 left (rotate), 1 right (zoom), 2 middle (pan)
  std::array<double, 2> from{0, 0}, to{0, 0};
  double steps = 0;     // wheel
  std::string key;      // key: a key name (keys in docs/viewer.md)
  std::string text;     // mark: its name; screenshot / save_scene / wait_file: the path; tf: the colour map
  std::vector<TfModel::OpacityPoint> points;  // tf (empty: keep the points)
  std::optional<std::array<double, 2>> window;  // tf: the colour window; channel: the channel's window
  int channel = -1;     // tf: the channel edited (selected first; -1: the one selected); channel: which
  std::optional<bool> visible;  // channel
  std::optional<Vec3> color;    // channel
  std::optional<double> gamma;  // channel
  BlendChoice blend;  // blend (its mode, and iso's value)
  std::optional<ClipBox> box;   // clip (none: the box removed)
  Camera camera;        // camera
  int width = 0, height = 0;  // resize
  OverlaySet overlays;        // overlays: those drawn
  // keyframe: key "add" (at `time`, or after the last where negative), "remove" or "time" (keyframe
  // `index` moved to `time`); write_movie: `index` frames (0: the timeline's span at `fps`).
  int index = 0;
  double time = -1, fps = 30;
};

// Reads and checks the file (bounded JSON; unknown keys and types fail with the event's index).
// {"random": {"seconds": S, "seed": N}} in the list expands into S seconds of random drags,
// wheel steps and transfer-function moves (the soak).
std::vector<ReplayEvent> read_replay(const std::string& path);

// Plays the events against the frame clock. Call step() once per frame.
class Replay {
 public:
  explicit Replay(std::vector<ReplayEvent> events) : events_(std::move(events)) {}
  struct Handler {
    virtual ~Handler() = default;
    virtual void drag(int button, double x, double y, int phase) = 0;  // phase 0 press, 1 move, 2 release
    virtual void wheel(double steps) = 0;
    virtual void key(const std::string& name) = 0;
    virtual void tf(const ReplayEvent& e) = 0;
    virtual void channel(const ReplayEvent& e) = 0;  // a channel shown, hidden, recoloured, ...
    virtual void blend(BlendChoice blend) = 0;
    virtual void clip(const std::optional<ClipBox>& box) = 0;
    virtual void camera(const Camera& c) = 0;
    virtual bool refined() const = 0;
    virtual void mark(const std::string& name) = 0;
    virtual void screenshot(const std::string& path) = 0;
    virtual void save_scene(const std::string& path) = 0;
    virtual void window(const ReplayEvent& e) = 0;  // resize, minimise, restore, close
    // Overlays and keyframes (issue 33): default no-ops for handlers that do not draw.
    virtual void overlays(const OverlaySet&) {}
    virtual void keyframes(const ReplayEvent&) {}  // keyframe, save_timeline, write_movie, play
    virtual bool playing() const { return false; }  // a play event lasts while this is true
  };
  // Runs what is due at `now` (seconds); throws Error when a wait times out.
  void step(double now, Handler& h);
  bool done() const { return next_ >= events_.size(); }

 private:
  std::vector<ReplayEvent> events_;
  size_t next_ = 0;
  double ready_at_ = -1;   // when the current event may start (previous end + after)
  double started_ = -1;    // when the current event started (drags, marks, waits)
};

}  // namespace sparsecast::view
