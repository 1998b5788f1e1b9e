#include "view/keyframes.hpp"

#include <algorithm>
#include <cmath>

#include "util/error.hpp"

namespace sparsecast::view {
namespace {

void check_time(double t) {
  if (!(std::isfinite(t) && t >= 0 && t <= 1e6)) throw Error("a keyframe's time must be 0..1e6 seconds");
}

}  // namespace

size_t KeyframeList::add(Keyframe key) {
  check_time(key.time);
  if (keys_.size() >= kMaxKeyframes) throw Error("at most " + std::to_string(kMaxKeyframes) + " keyframes");
  auto it = std::lower_bound(keys_.begin(), keys_.end(), key.time,
                             [](const Keyframe& k, double t) { return k.time < t; });
  if (it != keys_.end() && it->time == key.time) {
    *it = std::move(key);
  } else {
    it = keys_.insert(it, std::move(key));
  }
  return size_t(it - keys_.begin());
}

void KeyframeList::remove(size_t index) {
  if (index >= keys_.size()) throw Error("no keyframe " + std::to_string(index) + " (there are " + std::to_string(keys_.size()) + ")");
  keys_.erase(keys_.begin() + long(index));
}

size_t KeyframeList::set_time(size_t index, double time) {
  if (index >= keys_.size()) throw Error("no keyframe " + std::to_string(index) + " (there are " + std::to_string(keys_.size()) + ")");
  check_time(time);
  for (size_t i = 0; i < keys_.size(); ++i)
    if (i != index && keys_[i].time == time) throw Error("keyframe " + std::to_string(i) + " is at that time already");
  Keyframe k = keys_[index];
  keys_.erase(keys_.begin() + long(index));
  k.time = time;
  return add(std::move(k));
}

Timeline KeyframeList::timeline() const {
  if (keys_.empty()) throw Error("no keyframes: add one from the current view first");
  return Timeline{keys_};
}

std::string KeyframeList::json_text() const { return timeline_to_json(timeline()).dump(2) + "\n"; }

Keyframe keyframe_of(double time, const Camera& c, const std::optional<TransferFunction>& table,
                     const std::vector<std::pair<uint32_t, std::pair<double, double>>>& windows, const Clip& clip) {
  Keyframe k;
  k.time = time;
  CameraDesc& d = k.look.camera;
  d.eye = c.eye, d.at = c.at, d.up = c.up, d.fov = c.fov_deg, d.ortho = c.ortho;
  if (c.ortho) d.ortho_height = c.ortho_height;
  k.look.tf = table;
  for (const auto& [index, window] : windows) k.look.channels.looks.push_back(ChannelLook{.index = index, .window = window});
  k.look.clip = clip_desc(clip);
  return k;
}

}  // namespace sparsecast::view
