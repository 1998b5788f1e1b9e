#include "app/scene_file.hpp"

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "core/error.hpp"
#include "core/json_input.hpp"
#include "core/transfer_function.hpp"

namespace sparsecast::app {
namespace {

using nlohmann::json;

// Rejects keys outside `allowed`, so that a typo ("shadng") fails instead of being ignored.
void check_keys(const json& object, const std::string& where, std::initializer_list<const char*> allowed) {
  if (!object.is_object()) throw Error(where + " must be a JSON object");
  const std::set<std::string> keys(allowed.begin(), allowed.end());
  for (const auto& [key, value] : object.items())
    if (!keys.count(key)) {
      std::string list;
      for (const char* k : allowed) list += std::string(list.empty() ? "" : ", ") + k;
      throw Error(where + ": unknown key '" + key + "' (known: " + list + ")");
    }
}

double number(const json& v, const std::string& where) {
  if (!v.is_number()) throw Error(where + " must be a number");
  const double d = v.get<double>();
  if (!std::isfinite(d)) throw Error(where + " must be finite");
  return d;
}

std::string text(const json& v, const std::string& where) {
  if (!v.is_string()) throw Error(where + " must be a string");
  return v.get<std::string>();
}

bool boolean(const json& v, const std::string& where) {
  if (!v.is_boolean()) throw Error(where + " must be true or false");
  return v.get<bool>();
}

Vec3 vec3(const json& v, const std::string& where) {
  if (!v.is_array() || v.size() != 3) throw Error(where + " must be [x, y, z]");
  return {number(v[0], where), number(v[1], where), number(v[2], where)};
}

// "X,Y,Z" as the command-line options spell it.
std::string vec3_text(const json& v, const std::string& where) {
  const Vec3 p = vec3(v, where);
  std::ostringstream out;
  out.precision(17);
  out << p.x << "," << p.y << "," << p.z;
  return out.str();
}

std::string resolve(const std::string& path, const std::filesystem::path& folder) {
  const std::filesystem::path p(path);
  return p.is_absolute() || path.rfind("ramp:", 0) == 0 ? path : (folder / p).lexically_normal().string();
}

}  // namespace

Effects parse_effects_json(const json& e, const std::string& where) {
  check_keys(e, where, {"shading", "gradient_opacity", "jitter", "transfer_2d"});
  Effects out;
  if (e.contains("shading")) {
    const json& s = e["shading"];
    const std::string w = where + ".shading";
    if (s.is_boolean()) {
      out.shading = s.get<bool>();
    } else {
      check_keys(s, w, {"enabled", "ambient", "diffuse", "specular", "shininess", "lights"});
      out.shading = s.contains("enabled") ? boolean(s["enabled"], w + ".enabled") : true;
      if (s.contains("ambient")) out.ambient = number(s["ambient"], w + ".ambient");
      if (s.contains("diffuse")) out.diffuse = number(s["diffuse"], w + ".diffuse");
      if (s.contains("specular")) out.specular = number(s["specular"], w + ".specular");
      if (s.contains("shininess")) out.shininess = number(s["shininess"], w + ".shininess");
      if (s.contains("lights")) {
        if (!s["lights"].is_array()) throw Error(w + ".lights must be an array");
        for (size_t i = 0; i < s["lights"].size(); ++i) {
          const json& l = s["lights"][i];
          const std::string lw = w + ".lights[" + std::to_string(i) + "]";
          check_keys(l, lw, {"headlight", "direction", "colour", "color"});
          Light light;
          light.headlight = !l.contains("direction");
          if (l.contains("headlight")) light.headlight = boolean(l["headlight"], lw + ".headlight");
          if (l.contains("direction")) light.direction = vec3(l["direction"], lw + ".direction");
          if (!light.headlight && !l.contains("direction")) throw Error(lw + ": a light that is not a headlight needs a direction");
          for (const char* key : {"colour", "color"})
            if (l.contains(key)) {
              const Vec3 c = vec3(l[key], lw + "." + key);
              light.colour = {c.x, c.y, c.z};
            }
          out.lights.push_back(light);
        }
      }
    }
  }
  if (e.contains("gradient_opacity")) {
    const json& g = e["gradient_opacity"];
    const std::string w = where + ".gradient_opacity";
    if (g.is_boolean() && !g.get<bool>()) {
      out.gradient_opacity = false;
    } else {
      check_keys(g, w, {"points"});
      if (!g.contains("points") || !g["points"].is_array()) throw Error(w + " must be {\"points\": [[magnitude, factor], ...]}");
      out.gradient_opacity = true;
      for (size_t i = 0; i < g["points"].size(); ++i) {
        const json& p = g["points"][i];
        const std::string pw = w + ".points[" + std::to_string(i) + "]";
        if (!p.is_array() || p.size() != 2) throw Error(pw + " must be [magnitude, factor]");
        out.gradient_points.push_back({number(p[0], pw), number(p[1], pw)});
      }
    }
  }
  if (e.contains("jitter")) {
    const json& j = e["jitter"];
    const std::string w = where + ".jitter";
    if (j.is_boolean()) {
      out.jitter = j.get<bool>();
    } else {
      check_keys(j, w, {"enabled", "seed"});
      out.jitter = j.contains("enabled") ? boolean(j["enabled"], w + ".enabled") : true;
      if (j.contains("seed")) {
        const double seed = number(j["seed"], w + ".seed");
        if (seed < 0 || seed > 4294967295.0 || seed != std::floor(seed)) throw Error(w + ".seed must be an integer in [0, 2^32)");
        out.jitter_seed = uint32_t(seed);
      }
    }
  }
  if (e.contains("transfer_2d")) {
    const json& t = e["transfer_2d"];
    const std::string w = where + ".transfer_2d";
    if (t.is_boolean() && !t.get<bool>()) {
      out.transfer_2d = false;
    } else {
      parse_transfer_2d_json(t, w, out);
    }
  }
  validate(out);
  return out;
}

void parse_transfer_2d_json(const json& t, const std::string& where, Effects& out) {
  check_keys(t, where, {"rows"});
  if (!t.contains("rows") || !t["rows"].is_array())
    throw Error(where + " must be {\"rows\": [{\"gradient\": G, \"points\": [[value, r, g, b, a], ...]}, ...]}");
  out.transfer_2d = true;
  out.transfer_2d_gradients.clear();
  out.transfer_2d_rows.clear();
  for (size_t i = 0; i < t["rows"].size(); ++i) {
    const json& row = t["rows"][i];
    const std::string rw = where + ".rows[" + std::to_string(i) + "]";
    check_keys(row, rw, {"gradient", "points"});
    if (!row.contains("gradient")) throw Error(rw + " needs a gradient magnitude");
    out.transfer_2d_gradients.push_back(number(row["gradient"], rw + ".gradient"));
    json points = json::object();
    points["points"] = row.contains("points") ? row["points"] : json::array();
    out.transfer_2d_rows.push_back(TransferFunction::from_json_text(points.dump(), rw));
  }
  validate(out);
}

json effects_json(const Effects& e) {
  json out = json::object();
  if (e.shading) {
    json lights = json::array();
    for (const Light& l : effective_lights(e)) {
      json j = {{"colour", {l.colour[0], l.colour[1], l.colour[2]}}};
      if (l.headlight) j["headlight"] = true;
      else j["direction"] = {l.direction.x, l.direction.y, l.direction.z};
      lights.push_back(j);
    }
    out["shading"] = {{"ambient", e.ambient}, {"diffuse", e.diffuse}, {"specular", e.specular},
                      {"shininess", e.shininess}, {"lights", lights}};
  } else {
    out["shading"] = false;
  }
  if (e.gradient_opacity) {
    json points = json::array();
    for (const auto& p : e.gradient_points) points.push_back({p[0], p[1]});
    out["gradient_opacity"] = {{"points", points}};
  } else {
    out["gradient_opacity"] = false;
  }
  out["jitter"] = e.jitter ? json{{"seed", e.jitter_seed}} : json(false);
  if (e.transfer_2d) {
    json rows = json::array();
    for (size_t r = 0; r < e.transfer_2d_rows.size(); ++r) {
      json points = json::array();
      for (const auto& p : e.transfer_2d_rows[r].points)
        points.push_back({p.value, p.rgba[0], p.rgba[1], p.rgba[2], p.rgba[3]});
      rows.push_back({{"gradient", e.transfer_2d_gradients[r]}, {"points", points}});
    }
    out["transfer_2d"] = {{"rows", rows}};
  } else {
    out["transfer_2d"] = false;
  }
  return out;
}

json scene_json(const Scene& scene) {
  json volume = {{"path", std::filesystem::absolute(scene.input).lexically_normal().string()},
                 {"range", {scene.lo, scene.hi}}};
  if (!scene.dims_text.empty()) volume["dims"] = scene.dims_text;
  if (!scene.type_text.empty()) volume["type"] = scene.type_text;
  if (!scene.spacing_text.empty()) volume["spacing"] = {scene.info.spacing.x, scene.info.spacing.y, scene.info.spacing.z};
  const RenderSettings& s = scene.settings;
  const Camera& c = scene.camera;
  json camera = {{"eye", {c.eye.x, c.eye.y, c.eye.z}}, {"at", {c.at.x, c.at.y, c.at.z}},
                 {"up", {c.up.x, c.up.y, c.up.z}}, {"fov", c.fov_deg}, {"ortho", c.ortho}};
  if (c.ortho) camera["ortho_height"] = c.ortho_height;
  json quality = {{"sampling", s.sampling}, {"ess", ess_mode_name(s.ess)}, {"filter", filter_name(s.filter)},
                  {"ert", s.early_ray_termination}, {"ert_threshold", s.ert_threshold}, {"cells", scene.cells}};
  if (!scene.block_auto) quality["block"] = scene.block;
  json residency = {{"mode", scene.residency_text}};
  if (scene.budget_bytes) residency["budget"] = std::to_string(scene.budget_bytes);
  if (scene.max_image_bytes) residency["max_image_bytes"] = std::to_string(scene.max_image_bytes);
  json doc = {{"description", "saved by sparsecast view"},
              {"volume", volume},
              {"camera", camera},
              {"image", {{"width", s.width}, {"height", s.height}}},
              {"quality", quality},
              {"residency", residency},
              {"effects", effects_json(s.effects)}};
  if (!s.effects.transfer_2d) {  // a 2D function replaces the 1D one (load_scene refuses both)
    json points = json::array();
    for (const auto& p : scene.tf.points) points.push_back({p.value, p.rgba[0], p.rgba[1], p.rgba[2], p.rgba[3]});
    doc["transfer_function"] = {{"points", points}};
  }
  if (scene.device_text != "auto") doc["device"] = scene.device_text;
  return doc;
}

SceneOptions merge_scene_file(const SceneOptions& options) {
  SceneOptions o = options;
  if (options.scene.empty()) return o;
  const std::string& path = options.scene;
  const json doc = parse_json(read_json_file(path, "scene file"), "scene " + path);
  const std::string where = "scene " + path;
  check_keys(doc, where, {"volume", "transfer_function", "camera", "image", "quality", "residency", "device", "effects",
                          "description"});
  const std::filesystem::path folder = std::filesystem::absolute(path).parent_path();
  // Whether the command line gave an option (then it wins over the scene).
  auto given = [&](const char* name) { return options.cli && options.cli->count(name) > 0; };

  // Every section is parsed and checked (a typo fails even where the command line overrides
  // it); then each value is applied unless the command line gave its option.
  auto apply = [&](bool present, const char* option, auto&& assign) {
    if (present && !given(option)) assign();
  };
  if (doc.contains("volume")) {
    const json& v = doc["volume"];
    check_keys(v, where + ": volume", {"path", "dims", "type", "spacing", "range"});
    const std::string scene_path = v.contains("path") ? resolve(text(v["path"], "volume.path"), folder) : "";
    std::string dims, type, spacing, range;
    if (v.contains("dims")) {
      const json& d = v["dims"];
      if (d.is_string()) {
        dims = d.get<std::string>();
      } else if (d.is_array() && d.size() == 3) {
        for (int a = 0; a < 3; ++a) {
          const double n = number(d[a], "volume.dims");
          if (n < 1 || n > 2147483647.0 || n != std::floor(n)) throw Error("volume.dims must be positive integers");
          dims += (a ? "x" : "") + std::to_string(int64_t(n));
        }
      } else {
        throw Error("volume.dims must be \"WxHxD\" or [w, h, d]");
      }
    }
    if (v.contains("type")) type = text(v["type"], "volume.type");
    if (v.contains("spacing")) spacing = vec3_text(v["spacing"], "volume.spacing");
    if (v.contains("range")) {
      const json& r = v["range"];
      if (!r.is_array() || r.size() != 2) throw Error("volume.range must be [lo, hi]");
      std::ostringstream out;
      out.precision(17);
      out << number(r[0], "volume.range") << ":" << number(r[1], "volume.range");
      range = out.str();
    }
    // The section describes the scene's own volume: a volume given on the command line comes
    // with its own dims, type, spacing and range (its name, its header, its options).
    if (options.input.empty()) {
      o.input = scene_path;
      apply(!dims.empty(), "--dims", [&] { o.dims = dims; });
      apply(!type.empty(), "--type", [&] { o.type = type; });
      apply(!spacing.empty(), "--spacing", [&] { o.spacing = spacing; });
      apply(!range.empty(), "--range", [&] { o.range = range; });
    }
  }
  if (doc.contains("transfer_function")) {
    const json& tf = doc["transfer_function"];
    std::string file, inline_json;
    if (tf.is_string()) {
      file = resolve(tf.get<std::string>(), folder);
    } else if (tf.is_object()) {
      inline_json = tf.dump();
      TransferFunction::from_json_text(inline_json, "in scene " + path);  // checked here, also when --tf wins
    } else {
      throw Error("transfer_function must be {\"points\": [...]}, \"ramp:LO:HI\" or a file path");
    }
    apply(true, "--tf", [&] { o.tf = file, o.tf_json = inline_json; });
  }
  if (doc.contains("camera")) {
    const json& c = doc["camera"];
    check_keys(c, where + ": camera", {"eye", "at", "up", "fov", "ortho", "ortho_height", "view"});
    const std::string view = c.contains("view") ? text(c["view"], "camera.view") : "";
    const std::string eye = c.contains("eye") ? vec3_text(c["eye"], "camera.eye") : "";
    const std::string at = c.contains("at") ? vec3_text(c["at"], "camera.at") : "";
    const std::string up = c.contains("up") ? vec3_text(c["up"], "camera.up") : "";
    const double fov = c.contains("fov") ? number(c["fov"], "camera.fov") : o.fov;
    const bool ortho = c.contains("ortho") ? boolean(c["ortho"], "camera.ortho") : o.ortho;
    const double ortho_height = c.contains("ortho_height") ? number(c["ortho_height"], "camera.ortho_height") : o.ortho_height;
    // A camera on the command line (--eye, --at, --up or --view) replaces the scene's camera as a
    // whole, projection included: so an orthographic scene renders in perspective with --eye.
    const bool cli_camera = given("--eye") || given("--at") || given("--up") || given("--view");
    if (!cli_camera) {
      o.view = view, o.eye = eye, o.at = at, o.up = up;
      apply(true, "--fov", [&] { o.fov = fov; });
      apply(true, "--ortho", [&] { o.ortho = ortho; });
      apply(true, "--ortho-height", [&] { o.ortho_height = ortho_height; });
    }
  }
  if (doc.contains("image")) {
    const json& im = doc["image"];
    check_keys(im, where + ": image", {"width", "height"});
    if (!im.contains("width") || !im.contains("height")) throw Error("image needs width and height");
    const double w = number(im["width"], "image.width"), h = number(im["height"], "image.height");
    if (w != std::floor(w) || h != std::floor(h) || w < 1 || h < 1 || w > 16384 || h > 16384)
      throw Error("image.width and image.height must be integers in [1, 16384]");
    apply(true, "--size", [&] { o.size = std::to_string(int(w)) + "x" + std::to_string(int(h)); });
  }
  // `section.key` into `target` unless the command line gave `option`; parsed (and so checked)
  // either way.
  auto take_number = [&](const json& section, const char* name, const char* key, const char* option, double& target) {
    if (!section.contains(key)) return;
    const double value = number(section[key], std::string(name) + "." + key);
    apply(true, option, [&] { target = value; });
  };
  auto take_text = [&](const json& section, const char* name, const char* key, const char* option, std::string& target) {
    if (!section.contains(key)) return;
    const std::string value = text(section[key], std::string(name) + "." + key);
    apply(true, option, [&] { target = value; });
  };
  if (doc.contains("quality")) {
    const json& q = doc["quality"];
    check_keys(q, where + ": quality", {"sampling", "ess", "filter", "cells", "block", "ert", "ert_threshold"});
    take_number(q, "quality", "sampling", "--sampling", o.sampling);
    take_text(q, "quality", "ess", "--ess", o.ess);
    take_text(q, "quality", "filter", "--filter", o.filter);
    take_text(q, "quality", "cells", "--cells", o.cells);
    if (q.contains("block")) {
      const double b = number(q["block"], "quality.block");
      if (b != 1 && b != 2 && b != 4 && b != 8 && b != 16) throw Error("quality.block must be 1, 2, 4, 8 or 16");
      apply(true, "--block", [&] { o.block = unsigned(b); });
    }
    if (q.contains("ert")) {
      const bool ert = boolean(q["ert"], "quality.ert");
      apply(true, "--ert", [&] { o.ert = ert ? "on" : "off"; });
    }
    take_number(q, "quality", "ert_threshold", "--ert-threshold", o.ert_threshold);
  }
  if (doc.contains("residency")) {
    const json& r = doc["residency"];
    check_keys(r, where + ": residency", {"mode", "budget", "max_image_bytes"});
    take_text(r, "residency", "mode", "--residency", o.residency);
    take_text(r, "residency", "budget", "--budget", o.budget);
    take_text(r, "residency", "max_image_bytes", "--max-image-bytes", o.max_image_bytes);
  }
  if (doc.contains("device")) {
    const std::string device = text(doc["device"], "device");
    apply(true, "--device", [&] { o.device = device; });
  }
  if (doc.contains("effects")) o.effects = parse_effects_json(doc["effects"], "effects");
  return o;
}

}  // namespace sparsecast::app
