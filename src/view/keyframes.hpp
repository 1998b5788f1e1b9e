#pragma once
// The viewer's keyframes (issue 33 item 4), without a window (tests/test_view.cpp): a list of
// looks (camera, table or channel windows, clip) at times, kept sorted with times increasing, the
// timeline `sparsecast movie --timeline` reads (scene/timeline.hpp's one parser and serialiser).
#include <optional>
#include <string>
#include <vector>

#include "scene/timeline.hpp"

namespace sparsecast::view {

class KeyframeList {
 public:
  // Adds `key` at its time, replacing a keyframe at the same time; returns its index.
  size_t add(Keyframe key);
  void remove(size_t index);  // an index past the end: Error
  // Moves keyframe `index` to `time` (0..1e6 seconds, as the file allows); a time another keyframe
  // has is refused (times increase strictly). Returns the keyframe's new index.
  size_t set_time(size_t index, double time);
  const std::vector<Keyframe>& keys() const { return keys_; }
  bool empty() const { return keys_.empty(); }
  // The next free time: one second after the last keyframe (0 for the first).
  double next_time() const { return keys_.empty() ? 0.0 : keys_.back().time + 1.0; }
  Timeline timeline() const;  // at least one keyframe, else Error
  // The timeline file's text (timeline_to_json), written by the viewer through an atomic file.
  std::string json_text() const;

 private:
  std::vector<Keyframe> keys_;
};

// The look a keyframe keeps of the current view: the camera (eye, at, up, projection), the one
// table (single channel, no 2D function) or the drawn channels' windows, the clip box and planes.
Keyframe keyframe_of(double time, const Camera& camera, const std::optional<TransferFunction>& table,
                     const std::vector<std::pair<uint32_t, std::pair<double, double>>>& windows, const Clip& clip);

}  // namespace sparsecast::view
