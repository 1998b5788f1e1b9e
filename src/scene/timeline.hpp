#pragma once
// A movie's frames (issue 33): a turntable about the scene's up axis, or a keyframe timeline, and
// the interpolation between keyframes, as small pure functions (tests/test_timeline.cpp).
//
// A timeline file (docs/usage.md, "movie"): {"keyframes": [{"time": SECONDS, ...}, ...]}; each
// keyframe may give any of the scene file's "camera", "transfer_function", "channels" (windows)
// and "clip" (read by the scene file's own parser, scene_desc_from_json). Each of those is a track
// of its own, interpolated between the keyframes that give it and held before the first and after
// the last; a track no keyframe gives stays the scene's.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/camera.hpp"
#include "core/clip.hpp"
#include "core/transfer_function.hpp"
#include "scene/scene_desc.hpp"

namespace sparsecast {

struct Keyframe {
  double time = 0;  // seconds, increasing from one keyframe to the next
  SceneDesc look;   // camera, tf, channels, clip only
};

struct Timeline {
  std::vector<Keyframe> keys;  // at least one, sorted by time
  double duration() const { return keys.back().time - keys.front().time; }
};

// {"keyframes": [...]}: one-line Errors naming `where` and the keyframe for unknown keys, times not
// increasing or negative, more than kMaxKeyframes. Paths are relative to `folder`.
inline constexpr size_t kMaxKeyframes = 10000;
Timeline timeline_from_json(const nlohmann::json& doc, const std::filesystem::path& folder, const std::string& where);
Timeline read_timeline_file(const std::string& path);  // bounded JSON (util/json_input)
// The one serialiser (what the viewer saves): each keyframe's time and its look's camera,
// transfer_function, channels and clip in the scene file's form (to_json);
// timeline_from_json(timeline_to_json(t)) gives t's keyframes back.
nlohmann::json timeline_to_json(const Timeline& timeline);

// What one frame changes over the scene.
struct FrameLook {
  Camera camera;
  std::optional<TransferFunction> tf;                              // one channel's table
  std::vector<std::pair<uint32_t, std::pair<double, double>>> windows;  // channel index -> window
  std::optional<Clip> clip;
};

// The camera between two keyframes' cameras, s in [0, 1]: orbit about the target -- the target
// moves linearly, the distance from it linearly, the orientation (view direction and up) by the
// shortest rotation (quaternion slerp) -- fov and ortho height linearly, the projection A's until
// s = 1. s = 0 gives `a` and s = 1 gives `b` exactly.
Camera interpolate_camera(const Camera& a, const Camera& b, double s);
// The table between two tables: tables of as many points move point by point (value and RGBA
// linearly, so a step stays a step); others are evaluated at the union of both tables' values and
// mixed there (the mix of two piecewise linear functions is piecewise linear with those breaks).
TransferFunction interpolate_table(const TransferFunction& a, const TransferFunction& b, double s);
// Frame k of n of a turntable of `degrees` about the camera's up axis through its target: a full
// turn (a multiple of 360) spaces the n frames by degrees / n so the loop does not repeat its first
// frame; any other angle ends on it (degrees / (n - 1)). Frame 0 is `base` exactly.
Camera turntable_camera(const Camera& base, double degrees, unsigned k, unsigned n);
// The time of frame k of n over a timeline (the first keyframe at frame 0, the last at frame n-1).
double frame_time(const Timeline& timeline, unsigned k, unsigned n);

// Each keyframe's camera placed for the volume (build_camera) over the scene's camera by the scene
// layer's precedence (a view or eye replaces it, a projection alone refines it); nullopt where a
// keyframe gives none. What timeline_look takes as `cameras`.
std::vector<std::optional<Camera>> keyframe_cameras(const Timeline& timeline, const CameraDesc& scene_camera,
                                                    const VolumeInfo& info, const RenderSettings& settings);

// The look at time t. `cameras[i]`: keyframe i's camera placed for the volume (build_camera), or
// nullopt where the keyframe gives none; `base`: the scene's own look (held where no keyframe gives
// a track).
FrameLook timeline_look(const Timeline& timeline, const std::vector<std::optional<Camera>>& cameras, double t,
                        const FrameLook& base);

}  // namespace sparsecast
