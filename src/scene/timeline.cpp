#include "scene/timeline.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <set>

#include "scene/scene.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"

namespace sparsecast {
namespace {

using nlohmann::json;

double lerp(double a, double b, double s) { return a + (b - a) * s; }
Vec3 lerp(Vec3 a, Vec3 b, double s) { return {lerp(a.x, b.x, s), lerp(a.y, b.y, s), lerp(a.z, b.z, s)}; }

// Unit quaternions (w, x, y, z) for the camera's orientation.
using Quat = std::array<double, 4>;

// The rotation whose matrix has columns right, up, back (orthonormal, right-handed): Shepperd's
// method, taking the largest of the four squared terms so that the square root is of a number
// >= 1/4 (no cancellation).
Quat quat_from_basis(Vec3 r, Vec3 u, Vec3 b) {
  const double m00 = r.x, m01 = u.x, m02 = b.x, m10 = r.y, m11 = u.y, m12 = b.y, m20 = r.z, m21 = u.z, m22 = b.z;
  const double trace = m00 + m11 + m22;
  Quat q;
  if (trace > 0) {
    const double s = 2 * std::sqrt(trace + 1);
    q = {s / 4, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s};
  } else if (m00 > m11 && m00 > m22) {
    const double s = 2 * std::sqrt(1 + m00 - m11 - m22);
    q = {(m21 - m12) / s, s / 4, (m01 + m10) / s, (m02 + m20) / s};
  } else if (m11 > m22) {
    const double s = 2 * std::sqrt(1 + m11 - m00 - m22);
    q = {(m02 - m20) / s, (m01 + m10) / s, s / 4, (m12 + m21) / s};
  } else {
    const double s = 2 * std::sqrt(1 + m22 - m00 - m11);
    q = {(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, s / 4};
  }
  return q;
}

Vec3 rotate(const Quat& q, Vec3 v) {
  const Vec3 axis{q[1], q[2], q[3]};
  const Vec3 t = 2.0 * cross(axis, v);
  return v + q[0] * t + cross(axis, t);
}

// Shortest-path slerp; nearly equal rotations fall back to a normalised lerp (sin(theta) ~ 0).
Quat slerp(Quat a, const Quat& b, double s) {
  double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  if (d < 0) {
    for (double& c : a) c = -c;
    d = -d;
  }
  Quat q;
  if (d > 0.9995) {
    for (int i = 0; i < 4; ++i) q[i] = lerp(a[i], b[i], s);
  } else {
    const double theta = std::acos(std::min(d, 1.0));
    const double wa = std::sin((1 - s) * theta) / std::sin(theta), wb = std::sin(s * theta) / std::sin(theta);
    for (int i = 0; i < 4; ++i) q[i] = wa * a[i] + wb * b[i];
  }
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (double& c : q) c /= n;
  return q;
}

// The camera's orientation, or false where it has none (eye at the target, up along the view).
bool orientation(const Camera& c, Quat& q, double& distance) {
  const Vec3 d = c.eye - c.at;
  distance = length(d);
  if (!(distance > 0) || !std::isfinite(distance)) return false;
  const Vec3 back = d / distance;
  const Vec3 side = cross(c.up, back);
  if (!(length(side) > 1e-9)) return false;
  const Vec3 right = normalize(side);
  q = quat_from_basis(right, cross(back, right), back);
  return true;
}

// Where t falls among the times of the keyframes `on` (indices into the timeline): the pair and s.
struct Segment {
  size_t a = 0, b = 0;
  double s = 0;
};
Segment segment(const Timeline& tl, const std::vector<size_t>& on, double t) {
  if (t <= tl.keys[on.front()].time) return {on.front(), on.front(), 0};
  if (t >= tl.keys[on.back()].time) return {on.back(), on.back(), 0};
  size_t j = 0;
  while (j + 1 < on.size() && tl.keys[on[j + 1]].time <= t) ++j;
  const double t0 = tl.keys[on[j]].time, t1 = tl.keys[on[j + 1]].time;
  return {on[j], on[j + 1], (t - t0) / (t1 - t0)};  // t0 <= t < t1, so s in [0, 1)
}

void check_key_names(const json& object, const std::string& where, const std::set<std::string>& allowed) {
  if (!object.is_object()) throw Error(where + " must be a JSON object");
  for (const auto& [key, value] : object.items())
    if (!allowed.count(key)) {
      std::string list;
      for (const std::string& k : allowed) list += (list.empty() ? "" : ", ") + k;
      throw Error(where + ": unknown key '" + key + "' (known: " + list + ")");
    }
}

}  // namespace

Timeline timeline_from_json(const json& doc, const std::filesystem::path& folder, const std::string& where) {
  check_key_names(doc, where, {"keyframes", "description"});
  if (!doc.contains("keyframes") || !doc["keyframes"].is_array() || doc["keyframes"].empty())
    throw Error(where + ": needs \"keyframes\": [{\"time\": 0, ...}, ...] with at least one keyframe");
  const json& keys = doc["keyframes"];
  if (keys.size() > kMaxKeyframes) throw Error(where + ": more than " + std::to_string(kMaxKeyframes) + " keyframes");
  Timeline tl;
  for (size_t i = 0; i < keys.size(); ++i) {
    const std::string w = where + ": keyframe " + std::to_string(i);
    const json& k = keys[i];
    check_key_names(k, w, {"time", "camera", "transfer_function", "channels", "clip"});
    if (!k.contains("time") || !k["time"].is_number()) throw Error(w + " needs a \"time\" in seconds");
    Keyframe key;
    key.time = k["time"].get<double>();
    if (!std::isfinite(key.time) || key.time < 0 || key.time > 1e6)
      throw Error(w + ": time must be 0..1e6 seconds");
    if (!tl.keys.empty() && !(key.time > tl.keys.back().time))
      throw Error(w + ": times must increase from one keyframe to the next");
    json look = k;
    look.erase("time");
    key.look = scene_desc_from_json(look, folder, w);  // the scene file's own parser
    validate(key.look);
    for (const ChannelLook& c : key.look.channels.looks)
      if (c.visible || c.color || c.gamma || c.tf || !c.window)
        throw Error(w + ": a keyframe's channels give windows only ({\"index\": I, \"window\": [LO, HI]})");
    tl.keys.push_back(std::move(key));
  }
  return tl;
}

std::vector<std::optional<Camera>> keyframe_cameras(const Timeline& timeline, const CameraDesc& scene_camera,
                                                    const VolumeInfo& info, const RenderSettings& settings) {
  std::vector<std::optional<Camera>> cameras;
  for (const Keyframe& k : timeline.keys) {
    const CameraDesc& c = k.look.camera;
    if (c.view || c.eye || c.at || c.up || c.fov || c.ortho || c.ortho_height) {
      SceneDesc over, under;
      over.camera = c;
      under.camera = scene_camera;
      cameras.push_back(build_camera(merge(over, under).camera, info, settings));
    } else {
      cameras.push_back(std::nullopt);
    }
  }
  return cameras;
}

json timeline_to_json(const Timeline& timeline) {
  json keys = json::array();
  for (const Keyframe& k : timeline.keys) {
    // Only the tracks a keyframe may give: the rest of a SceneDesc is not the timeline's.
    SceneDesc look;
    look.camera = k.look.camera;
    look.tf = k.look.tf;
    look.channels.looks = k.look.channels.looks;
    look.clip = k.look.clip;
    json key = to_json(look);
    key["time"] = k.time;
    keys.push_back(key);
  }
  return {{"keyframes", keys}};
}

Timeline read_timeline_file(const std::string& path) {
  const std::string where = "timeline '" + path + "'";
  return timeline_from_json(parse_json(read_json_file(path, "timeline"), where),
                            std::filesystem::path(path).parent_path(), where);
}

Camera interpolate_camera(const Camera& a, const Camera& b, double s) {
  if (s <= 0) return a;
  if (s >= 1) return b;
  Camera c = a;
  c.at = lerp(a.at, b.at, s);
  c.fov_deg = lerp(a.fov_deg, b.fov_deg, s);
  c.ortho_height = lerp(a.ortho_height, b.ortho_height, s);
  Quat qa, qb;
  double da = 0, db = 0;
  if (orientation(a, qa, da) && orientation(b, qb, db)) {
    const Quat q = slerp(qa, qb, s);
    c.eye = c.at + lerp(da, db, s) * rotate(q, {0, 0, 1});
    c.up = rotate(q, {0, 1, 0});
  } else {  // no orientation to turn (eye at the target): positions and up linearly
    c.eye = lerp(a.eye, b.eye, s);
    c.up = lerp(a.up, b.up, s);
  }
  return c;
}

TransferFunction interpolate_table(const TransferFunction& a, const TransferFunction& b, double s) {
  if (s <= 0) return a;
  if (s >= 1) return b;
  TransferFunction t;
  if (a.points.size() == b.points.size()) {
    for (size_t i = 0; i < a.points.size(); ++i) {
      TransferFunction::Point p;
      p.value = lerp(a.points[i].value, b.points[i].value, s);
      for (int c = 0; c < 4; ++c) p.rgba[c] = lerp(a.points[i].rgba[c], b.points[i].rgba[c], s);
      t.points.push_back(p);
    }
    // Both sorted, so their mix is sorted too (a convex combination of two ordered pairs).
    return t;
  }
  std::set<double> values;
  for (const auto& p : a.points) values.insert(p.value);
  for (const auto& p : b.points) values.insert(p.value);
  for (double v : values) {
    const auto ea = a.evaluate(v), eb = b.evaluate(v);
    TransferFunction::Point p{v, {}};
    for (int c = 0; c < 4; ++c) p.rgba[c] = std::clamp(lerp(ea[c], eb[c], s), 0.0, 1.0);
    t.points.push_back(p);
  }
  return t;
}

Camera turntable_camera(const Camera& base, double degrees, unsigned k, unsigned n) {
  if (k == 0 || n <= 1) return base;
  const bool full_turn = std::fmod(std::fabs(degrees), 360.0) == 0.0;
  const double theta = degrees * (3.14159265358979323846 / 180.0) * double(k) / double(full_turn ? n : n - 1);
  const Vec3 axis = normalize(base.up);
  // Rodrigues' rotation of the eye's offset about the up axis through the target; up is the axis
  // itself, unchanged.
  const Vec3 v = base.eye - base.at;
  const double c = std::cos(theta), sn = std::sin(theta);
  Camera cam = base;
  cam.eye = base.at + (v * c + cross(axis, v) * sn + axis * (dot(axis, v) * (1 - c)));
  return cam;
}

double frame_time(const Timeline& tl, unsigned k, unsigned n) {
  if (n <= 1) return tl.keys.front().time;
  return tl.keys.front().time + tl.duration() * double(k) / double(n - 1);
}

FrameLook timeline_look(const Timeline& tl, const std::vector<std::optional<Camera>>& cameras, double t,
                        const FrameLook& base) {
  FrameLook look = base;
  std::vector<size_t> with_camera, with_tf, with_clip;
  std::map<uint32_t, std::vector<size_t>> with_window;
  for (size_t i = 0; i < tl.keys.size(); ++i) {
    const SceneDesc& d = tl.keys[i].look;
    if (i < cameras.size() && cameras[i]) with_camera.push_back(i);
    if (d.tf) with_tf.push_back(i);
    if (d.clip.box || d.clip.planes) with_clip.push_back(i);
    for (const ChannelLook& c : d.channels.looks) with_window[c.index].push_back(i);
  }
  if (!with_camera.empty()) {
    const Segment g = segment(tl, with_camera, t);
    look.camera = interpolate_camera(*cameras[g.a], *cameras[g.b], g.s);
  }
  if (!with_tf.empty()) {
    const Segment g = segment(tl, with_tf, t);
    look.tf = interpolate_table(*tl.keys[g.a].look.tf, *tl.keys[g.b].look.tf, g.s);
  }
  if (!with_clip.empty()) {
    const Segment g = segment(tl, with_clip, t);
    const Clip ca = clip_of(tl.keys[g.a].look.clip), cb = clip_of(tl.keys[g.b].look.clip);
    Clip c = ca;  // planes, and a box given at one end only, switch at the next keyframe
    if (ca.box && cb.box) {
      for (int axis = 0; axis < 3; ++axis)
        for (int e = 0; e < 2; ++e) (*c.box)[axis][e] = lerp((*ca.box)[axis][e], (*cb.box)[axis][e], g.s);
    }
    look.clip = c;
  }
  for (const auto& entry : with_window) {
    // Named, not a structured binding: clang 14 (the fuzz build) cannot capture those in lambdas.
    const auto& index = entry.first;
    const auto& on = entry.second;
    const Segment g = segment(tl, on, t);
    auto window_of = [&](size_t key) {
      for (const ChannelLook& c : tl.keys[key].look.channels.looks)
        if (c.index == index) return *c.window;
      return std::pair<double, double>{0, 1};  // not reached: `on` lists the keyframes that give it
    };
    const auto wa = window_of(g.a), wb = window_of(g.b);
    std::pair<double, double> w{lerp(wa.first, wb.first, g.s), lerp(wa.second, wb.second, g.s)};
    look.windows.erase(std::remove_if(look.windows.begin(), look.windows.end(),
                                      [&](const auto& x) { return x.first == index; }),
                       look.windows.end());
    look.windows.push_back({index, w});
  }
  return look;
}

}  // namespace sparsecast
