#include "view/replay.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <set>

#include "util/error.hpp"
#include "scene/option_syntax.hpp"
#include "scene/timeline.hpp"
#include "util/json_input.hpp"
#include "view/window.hpp"

namespace sparsecast::view {
namespace {

using nlohmann::json;

double number(const json& e, const char* key, const std::string& where, double fallback, double lo, double hi) {
  if (!e.contains(key)) return fallback;
  if (!e[key].is_number()) throw Error(where + ": " + key + " must be a number");
  const double v = e[key].get<double>();
  if (!(v >= lo && v <= hi)) throw Error(where + ": " + key + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return v;
}

std::array<double, 2> pair(const json& e, const char* key, const std::string& where) {
  if (!e.contains(key) || !e[key].is_array() || e[key].size() != 2 || !e[key][0].is_number() || !e[key][1].is_number())
    throw Error(where + ": " + key + " must be [x, y]");
  const std::array<double, 2> p{e[key][0].get<double>(), e[key][1].get<double>()};
  if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || std::fabs(p[0]) > 1e6 || std::fabs(p[1]) > 1e6)
    throw Error(where + ": " + key + " must be finite pixel coordinates");
  return p;
}

Vec3 vec3(const json& e, const char* key, const std::string& where) {
  if (!e.contains(key) || !e[key].is_array() || e[key].size() != 3) throw Error(where + ": " + key + " must be [x, y, z]");
  Vec3 v;
  for (int a = 0; a < 3; ++a) {
    if (!e[key][a].is_number()) throw Error(where + ": " + key + " must be [x, y, z]");
    v[a] = e[key][a].get<double>();
  }
  return v;
}

std::string text(const json& e, const char* key, const std::string& where) {
  if (!e.contains(key) || !e[key].is_string()) throw Error(where + ": " + key + " must be a string");
  return e[key].get<std::string>();
}

void check_keys(const json& e, const std::string& where, std::set<std::string> allowed) {
  allowed.insert({"type", "after"});
  for (const auto& [k, v] : e.items())
    if (!allowed.count(k)) throw Error(where + ": unknown key '" + k + "'");
}

// Seconds of random interaction, reproducible from the seed: drags with each button, wheel steps,
// and opacity points moved, each a second or two apart.
void expand_random(const json& r, const std::string& where, std::vector<ReplayEvent>& out) {
  check_keys(r, where, {"seconds", "seed"});
  const double seconds = number(r, "seconds", where, 60, 0, 1e6);
  std::mt19937 rng(uint32_t(number(r, "seed", where, 1, 0, 4294967295.0)));
  std::uniform_real_distribution<double> u(0, 1);
  for (double t = 0; t < seconds;) {
    ReplayEvent e;
    e.after = 0.1 + 0.4 * u(rng);
    const double pick = u(rng);
    if (pick < 0.6) {
      e.kind = ReplayEvent::Kind::Drag;
      e.button = pick < 0.4 ? 0 : (pick < 0.5 ? 2 : 1);
      e.duration = 0.3 + 1.2 * u(rng);
      e.from = {200 + 600 * u(rng), 150 + 450 * u(rng)};
      e.to = {e.from[0] + 300 * (u(rng) - 0.5), e.from[1] + 300 * (u(rng) - 0.5)};
      if (e.button == 1) e.to[1] = e.from[1] + 40 * (u(rng) - 0.5);  // zooming by drag: gently
    } else if (pick < 0.75) {
      e.kind = ReplayEvent::Kind::Wheel;
      e.steps = std::round(4 * (u(rng) - 0.5));
    } else if (pick < 0.95) {
      e.kind = ReplayEvent::Kind::Tf;  // the points are chosen by the viewer from `steps` (a seed)
      e.steps = std::floor(u(rng) * 1e6);
    } else {
      e.kind = ReplayEvent::Kind::Key;
      e.key = "r";
    }
    t += e.after + e.duration;
    out.push_back(e);
  }
}

}  // namespace

std::vector<ReplayEvent> read_replay(const std::string& path) {
  const json doc = parse_json(read_json_file(path, "replay file"), "replay " + path);
  const json* list = &doc;
  if (doc.is_object()) {
    if (!doc.contains("events")) throw Error("replay " + path + ": expected {\"events\": [...]}");
    list = &doc["events"];
  }
  if (!list->is_array()) throw Error("replay " + path + ": events must be an array");
  std::vector<ReplayEvent> out;
  for (size_t i = 0; i < list->size(); ++i) {
    const json& e = (*list)[i];
    const std::string where = "replay " + path + ": event " + std::to_string(i);
    if (!e.is_object()) throw Error(where + " must be an object");
    if (e.contains("random")) {
      expand_random(e["random"], where, out);
      continue;
    }
    const std::string type = text(e, "type", where);
    ReplayEvent r;
    r.after = number(e, "after", where, 0, 0, 1e6);
    using K = ReplayEvent::Kind;
    if (type == "drag") {
      check_keys(e, where, {"button", "from", "to", "duration"});
      r.kind = K::Drag;
      const std::string b = e.contains("button") ? text(e, "button", where) : "left";
      r.button = b == "left" ? 0 : b == "right" ? 1 : b == "middle" ? 2 : -1;
      if (r.button < 0) throw Error(where + ": button must be left, right or middle");
      r.from = pair(e, "from", where);
      r.to = pair(e, "to", where);
      r.duration = number(e, "duration", where, 0.5, 0, 1e6);
    } else if (type == "wheel") {
      check_keys(e, where, {"steps"});
      r.kind = K::Wheel;
      r.steps = number(e, "steps", where, 1, -1e3, 1e3);
    } else if (type == "key") {
      check_keys(e, where, {"key"});
      r.kind = K::Key;
      r.key = text(e, "key", where);
      static const std::set<std::string> keys = {"x", "y", "z", "X", "Y", "Z", "r", "h", "p", "s", "q", "escape"};
      if (!keys.count(r.key)) throw Error(where + ": unknown key '" + r.key + "' (known: x y z X Y Z r h p s q escape)");
    } else if (type == "tf") {
      check_keys(e, where, {"points", "colormap", "window", "channel"});
      r.kind = K::Tf;
      r.steps = -1;
      r.channel = int(number(e, "channel", where, -1, 0, 63));
      if (e.contains("points")) {
        if (!e["points"].is_array() || e["points"].size() < 2) throw Error(where + ": points must be [[value, alpha], ...] (two or more)");
        for (const json& p : e["points"]) {
          if (!p.is_array() || p.size() != 2 || !p[0].is_number() || !p[1].is_number())
            throw Error(where + ": points must be [[value, alpha], ...]");
          r.points.push_back({p[0].get<double>(), p[1].get<double>()});
        }
      }
      if (e.contains("colormap")) {
        r.text = text(e, "colormap", where);
        const auto& names = colormap_names();
        if (std::find(names.begin(), names.end(), r.text) == names.end())
          throw Error(where + ": unknown colormap '" + r.text + "'");
      }
      if (e.contains("window")) {
        r.window = pair(e, "window", where);
        if (!((*r.window)[0] < (*r.window)[1])) throw Error(where + ": window must be [lo, hi] with lo < hi");
      }
    } else if (type == "channel") {
      check_keys(e, where, {"channel", "visible", "color", "window", "gamma"});
      r.kind = K::Channel;
      if (!e.contains("channel")) throw Error(where + ": a channel event needs channel (its place in the list, 0..)");
      r.channel = int(number(e, "channel", where, 0, 0, 63));
      if (e.contains("visible")) {
        if (!e["visible"].is_boolean()) throw Error(where + ": visible must be true or false");
        r.visible = e["visible"].get<bool>();
      }
      if (e.contains("color")) r.color = vec3(e, "color", where);  // range-checked where applied
      if (e.contains("window")) r.window = pair(e, "window", where);
      if (e.contains("gamma")) r.gamma = number(e, "gamma", where, 1, 1e-6, 100);
    } else if (type == "blend") {
      check_keys(e, where, {"mode"});
      r.kind = K::Blend;
      r.blend = parse_blend(text(e, "mode", where), where + ": mode");
    } else if (type == "clip") {
      check_keys(e, where, {"box"});
      r.kind = K::Clip;
      if (e.contains("box") && !e["box"].is_null()) {
        const json& b = e["box"];
        if (!b.is_array() || b.size() != 3) throw Error(where + ": box must be [[x0, x1], [y0, y1], [z0, z1]] or null");
        ClipBox box;
        for (int a = 0; a < 3; ++a) {
          if (!b[a].is_array() || b[a].size() != 2 || !b[a][0].is_number() || !b[a][1].is_number())
            throw Error(where + ": box must be [[x0, x1], [y0, y1], [z0, z1]] or null");
          box[a] = {b[a][0].get<double>(), b[a][1].get<double>()};
        }
        validate(Clip{.box = box}, (where + ": box").c_str());
        r.box = box;
      }
    } else if (type == "camera") {
      check_keys(e, where, {"eye", "at", "up", "fov"});
      r.kind = K::Camera;
      for (const char* key : {"eye", "at"})  // named when missing, rather than as malformed
        if (!e.contains(key)) throw Error(where + ": a camera event needs eye and at (" + key + " is missing)");
      r.camera.eye = vec3(e, "eye", where);
      r.camera.at = vec3(e, "at", where);
      if (e.contains("up")) r.camera.up = vec3(e, "up", where);
      r.camera.fov_deg = number(e, "fov", where, 30, 1e-3, 179);
    } else if (type == "wait_refined") {
      check_keys(e, where, {"timeout"});
      r.kind = K::WaitRefined;
      r.duration = number(e, "timeout", where, 120, 0, 1e6);
    } else if (type == "wait_file") {  // a test's signal: it has looked at the window
      check_keys(e, where, {"path", "timeout"});
      r.kind = K::WaitFile;
      r.text = text(e, "path", where);
      r.duration = number(e, "timeout", where, 120, 0, 1e6);
    } else if (type == "mark") {
      check_keys(e, where, {"name", "hold"});
      r.kind = K::Mark;
      r.text = text(e, "name", where);
      r.duration = number(e, "hold", where, 0, 0, 1e6);
    } else if (type == "screenshot" || type == "save_scene") {
      check_keys(e, where, {"path"});
      r.kind = type == "screenshot" ? K::Screenshot : K::SaveScene;
      r.text = text(e, "path", where);
    } else if (type == "resize") {
      check_keys(e, where, {"size"});
      r.kind = K::Resize;
      const auto s = pair(e, "size", where);  // finite and within 1e6 (pair): the conversions below are exact
      if (s[0] != std::floor(s[0]) || s[1] != std::floor(s[1])) throw Error(where + ": size must be whole pixels");
      check_window_size(long(s[0]), long(s[1]), where + ": size");
      r.width = int(s[0]), r.height = int(s[1]);
    } else if (type == "overlays") {
      check_keys(e, where, {"show"});
      r.kind = K::Overlays;
      r.overlays = parse_overlays(text(e, "show", where), (where + ": show").c_str());
    } else if (type == "keyframe") {
      check_keys(e, where, {"action", "index", "time"});
      r.kind = K::Keyframe;
      r.key = e.contains("action") ? text(e, "action", where) : "add";
      if (r.key != "add" && r.key != "remove" && r.key != "time") throw Error(where + ": action must be add, remove or time");
      r.index = int(number(e, "index", where, 0, 0, double(kMaxKeyframes)));
      r.time = number(e, "time", where, -1, 0, 1e6);
      if (r.key == "time" && r.time < 0) throw Error(where + ": action time needs a time");
    } else if (type == "save_timeline") {
      check_keys(e, where, {"path"});
      r.kind = K::SaveTimeline;
      r.text = text(e, "path", where);
    } else if (type == "write_movie") {
      check_keys(e, where, {"path", "frames", "fps"});
      r.kind = K::WriteMovie;
      r.text = text(e, "path", where);
      r.index = int(number(e, "frames", where, 0, 0, 100000));
      r.fps = number(e, "fps", where, 30, 1, 240);
    } else if (type == "play") {
      check_keys(e, where, {});
      r.kind = K::Play;
    } else if (type == "minimise" || type == "restore" || type == "close") {
      check_keys(e, where, {});
      r.kind = type == "minimise" ? K::Minimise : type == "restore" ? K::Restore : K::Close;
    } else {
      throw Error(where + ": unknown type '" + type +
                  "' (known: drag, wheel, key, tf, channel, blend, clip, camera, wait_refined, wait_file, mark, screenshot, save_scene, resize, "
                  "minimise, restore, close, overlays, keyframe, save_timeline, write_movie, play; or {\"random\": {...}})");
    }
    out.push_back(r);
  }
  return out;
}

void Replay::step(double now, Handler& h) {
  using K = ReplayEvent::Kind;
  while (next_ < events_.size()) {
    const ReplayEvent& e = events_[next_];
    if (ready_at_ < 0) ready_at_ = now + e.after;
    if (now < ready_at_) return;
    if (started_ < 0) started_ = now;
    const double t = now - started_;
    bool finished = true;
    switch (e.kind) {
      case K::Drag: {
        if (t == 0) h.drag(e.button, e.from[0], e.from[1], 0);
        const double f = e.duration > 0 ? std::min(1.0, t / e.duration) : 1.0;
        h.drag(e.button, e.from[0] + f * (e.to[0] - e.from[0]), e.from[1] + f * (e.to[1] - e.from[1]), f < 1 ? 1 : 2);
        finished = f >= 1;
        break;
      }
      case K::Wheel: h.wheel(e.steps); break;
      case K::Key: h.key(e.key); break;
      case K::Tf: h.tf(e); break;
      case K::Channel: h.channel(e); break;
      case K::Blend: h.blend(e.blend); break;
      case K::Clip: h.clip(e.box); break;
      case K::Camera: h.camera(e.camera); break;
      case K::WaitRefined:
        finished = h.refined();
        if (!finished && t > e.duration)
          throw Error("replay: the frame was not refined within " + std::to_string(int(e.duration)) + " s");
        break;
      case K::WaitFile:
        finished = std::filesystem::exists(e.text);
        if (!finished && t > e.duration)
          throw Error("replay: " + e.text + " did not appear within " + std::to_string(int(e.duration)) + " s");
        break;
      case K::Mark:
        if (t == 0) h.mark(e.text);
        finished = t >= e.duration;
        break;
      case K::Screenshot: h.screenshot(e.text); break;
      case K::SaveScene: h.save_scene(e.text); break;
      case K::Overlays: h.overlays(e.overlays); break;
      case K::Keyframe:
      case K::SaveTimeline:
      case K::WriteMovie: h.keyframes(e); break;
      case K::Play:
        if (t == 0) h.keyframes(e);
        finished = !h.playing();
        break;
      default: h.window(e); break;
    }
    if (!finished) return;
    ++next_;
    ready_at_ = -1;
    started_ = -1;
    // The next event's `after` counts from now; one that is due at once runs in the same frame
    // (a drag starts its press here, its motion in the frames that follow).
    if (e.kind == K::Drag || e.kind == K::Mark || e.kind == K::WaitRefined || e.kind == K::WaitFile || e.kind == K::Play)
      return;
  }
}

}  // namespace sparsecast::view
