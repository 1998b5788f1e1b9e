#include <cmath>
#include <filesystem>
#include <set>

#include "util/error.hpp"
#include "util/json_input.hpp"
#include "io/chunk_store.hpp"
#include "scene/scene_desc.hpp"

// The scene file (docs/scenes.md) <-> SceneDesc: the one parser and the one serialiser.
namespace sparsecast {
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

std::string resolve_path(const std::string& path, const std::filesystem::path& folder) {
  const std::filesystem::path p(path);
  // A Zarr URL is where it is; a path is relative to the scene file.
  return p.is_absolute() || zarr::is_url(path) ? path : (folder / p).lexically_normal().string();
}

uint64_t byte_size(const json& v, const std::string& where) {
  if (v.is_string()) return parse_byte_size(v.get<std::string>(), where.c_str());
  const double d = number(v, where);
  if (!(d >= 1 && d <= 1e18) || d != std::floor(d)) throw Error(where + " must be a size like \"512M\" or a positive integer");
  return uint64_t(d);
}

json vec_json(const Vec3& v) { return {v.x, v.y, v.z}; }

json points_json(const TransferFunction& tf) {
  json points = json::array();
  for (const auto& p : tf.points) points.push_back({p.value, p.rgba[0], p.rgba[1], p.rgba[2], p.rgba[3]});
  return {{"points", points}};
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
      json row = points_json(e.transfer_2d_rows[r]);
      row["gradient"] = e.transfer_2d_gradients[r];
      rows.push_back(row);
    }
    out["transfer_2d"] = {{"rows", rows}};
  } else {
    out["transfer_2d"] = false;
  }
  return out;
}

namespace {

// {"box": [[x0, x1], [y0, y1], [z0, z1]], "planes": [{"point": [x, y, z], "normal": [x, y, z]}, ...]}
ClipDesc parse_clip_json(const json& c, const std::string& where) {
  check_keys(c, where, {"box", "planes"});
  ClipDesc d;
  if (c.contains("box")) {
    const json& b = c["box"];
    const std::string w = where + ".box";
    if (!b.is_array() || b.size() != 3) throw Error(w + " must be [[x0, x1], [y0, y1], [z0, z1]]");
    ClipBox box{};
    for (size_t a = 0; a < 3; ++a) {
      if (!b[a].is_array() || b[a].size() != 2) throw Error(w + " must be [[x0, x1], [y0, y1], [z0, z1]]");
      box[a] = {number(b[a][0], w), number(b[a][1], w)};
    }
    d.box = box;
  }
  if (c.contains("planes")) {
    const json& ps = c["planes"];
    if (!ps.is_array()) throw Error(where + ".planes must be an array of {\"point\": [x, y, z], \"normal\": [x, y, z]}");
    std::vector<ClipPlane> planes;
    for (size_t i = 0; i < ps.size(); ++i) {
      const std::string pw = where + ".planes[" + std::to_string(i) + "]";
      check_keys(ps[i], pw, {"point", "normal"});
      if (!ps[i].contains("point") || !ps[i].contains("normal")) throw Error(pw + " needs a point and a normal");
      planes.push_back({vec3(ps[i]["point"], pw + ".point"), vec3(ps[i]["normal"], pw + ".normal")});
    }
    d.planes = planes;
  }
  validate(clip_of(d), where.c_str());
  return d;
}

json clip_json(const ClipDesc& d) {
  json out = json::object();
  if (d.box) {
    json box = json::array();
    for (const auto& [lo, hi] : *d.box) box.push_back({lo, hi});
    out["box"] = box;
  }
  if (d.planes) {
    json planes = json::array();
    for (const ClipPlane& p : *d.planes) planes.push_back({{"point", vec_json(p.point)}, {"normal", vec_json(p.normal)}});
    out["planes"] = planes;
  }
  return out;
}

}  // namespace

SceneDesc scene_desc_from_json(const json& doc, const std::filesystem::path& folder, const std::string& where) {
  SceneDesc d;
  check_keys(doc, where, {"volume", "transfer_function", "camera", "image", "quality", "residency", "device", "blend", "clip",
                          "effects", "description", "channels", "shown_channels", "overlays"});
  if (doc.contains("description")) d.description = text(doc["description"], "description");
  if (doc.contains("volume")) {
    const json& v = doc["volume"];
    check_keys(v, where + ": volume", {"path", "dims", "type", "spacing", "range"});
    if (v.contains("path")) d.volume.path = resolve_path(text(v["path"], "volume.path"), folder);
    if (v.contains("dims")) {
      const json& j = v["dims"];
      if (j.is_string()) {
        d.volume.dims = parse_dims(j.get<std::string>());
      } else if (j.is_array() && j.size() == 3) {
        Dims dims{};
        for (int a = 0; a < 3; ++a) {
          const double n = number(j[a], "volume.dims");
          if (n < 1 || n > 2147483647.0 || n != std::floor(n)) throw Error("volume.dims must be positive integers");
          dims[a] = uint32_t(n);
        }
        d.volume.dims = dims;
      } else {
        throw Error("volume.dims must be \"WxHxD\" or [w, h, d]");
      }
    }
    if (v.contains("type")) d.volume.type = parse_voxel_type(text(v["type"], "volume.type"));
    if (v.contains("spacing")) d.volume.spacing = vec3(v["spacing"], "volume.spacing");
    if (v.contains("range")) {
      const json& r = v["range"];
      if (!r.is_array() || r.size() != 2) throw Error("volume.range must be [lo, hi]");
      const double lo = number(r[0], "volume.range"), hi = number(r[1], "volume.range");
      if (!(lo < hi) || !std::isfinite(hi - lo)) throw Error("volume.range must be [lo, hi] with lo < hi and a finite span");
      d.volume.range = std::pair{lo, hi};
    }
  }
  if (doc.contains("transfer_function")) {
    const json& tf = doc["transfer_function"];
    if (tf.is_string()) {
      const std::string s = tf.get<std::string>();
      d.tf = TransferFunction::parse_option(s.rfind("ramp:", 0) == 0 ? s : resolve_path(s, folder));
    } else if (tf.is_object()) {
      d.tf = TransferFunction::from_json_text(tf.dump(), "in " + where);
    } else {
      throw Error("transfer_function must be {\"points\": [...]}, \"ramp:LO:HI\" or a file path");
    }
  }
  if (doc.contains("camera")) {
    const json& c = doc["camera"];
    check_keys(c, where + ": camera", {"eye", "at", "up", "fov", "ortho", "ortho_height", "view"});
    if (c.contains("view")) d.camera.view = parse_axis_view(text(c["view"], "camera.view"), "camera.view");
    if (c.contains("eye")) d.camera.eye = vec3(c["eye"], "camera.eye");
    if (c.contains("at")) d.camera.at = vec3(c["at"], "camera.at");
    if (c.contains("up")) d.camera.up = vec3(c["up"], "camera.up");
    if (c.contains("fov")) d.camera.fov = number(c["fov"], "camera.fov");
    if (c.contains("ortho")) d.camera.ortho = boolean(c["ortho"], "camera.ortho");
    if (c.contains("ortho_height")) d.camera.ortho_height = number(c["ortho_height"], "camera.ortho_height");
  }
  if (doc.contains("image")) {
    const json& im = doc["image"];
    check_keys(im, where + ": image", {"width", "height"});
    if (!im.contains("width") || !im.contains("height")) throw Error("image needs width and height");
    const double w = number(im["width"], "image.width"), h = number(im["height"], "image.height");
    if (w != std::floor(w) || h != std::floor(h) || w < 1 || h < 1 || w > 16384 || h > 16384)
      throw Error("image.width and image.height must be integers in [1, 16384]");
    d.width = unsigned(w), d.height = unsigned(h);
  }
  if (doc.contains("quality")) {
    const json& q = doc["quality"];
    check_keys(q, where + ": quality", {"sampling", "ess", "filter", "cells", "block", "ert", "ert_threshold", "opacity_correction"});
    if (q.contains("sampling")) d.quality.sampling = number(q["sampling"], "quality.sampling");
    if (q.contains("ess")) {
      const std::string e = text(q["ess"], "quality.ess");
      d.quality.ess = e == "auto" ? AutoOr<EssMode>{} : AutoOr<EssMode>{parse_ess_mode(e)};
    }
    if (q.contains("filter")) {
      const std::string f = text(q["filter"], "quality.filter");
      d.quality.filter = f == "auto" ? AutoOr<Filter>{} : AutoOr<Filter>{parse_filter(f)};
    }
    if (q.contains("cells")) d.quality.cells = parse_cells(text(q["cells"], "quality.cells"), "quality.cells");
    if (q.contains("block")) {
      const double b = number(q["block"], "quality.block");
      if (b != 1 && b != 2 && b != 4 && b != 8 && b != 16) throw Error("quality.block must be 1, 2, 4, 8 or 16");
      d.quality.block = unsigned(b);
    }
    if (q.contains("ert")) d.quality.ert = boolean(q["ert"], "quality.ert");
    if (q.contains("ert_threshold")) d.quality.ert_threshold = number(q["ert_threshold"], "quality.ert_threshold");
    if (q.contains("opacity_correction"))
      d.quality.opacity_table = parse_opacity_correction(text(q["opacity_correction"], "quality.opacity_correction"),
                                                         "quality.opacity_correction");
  }
  if (doc.contains("residency")) {
    const json& r = doc["residency"];
    check_keys(r, where + ": residency", {"mode", "budget", "max_image_bytes"});
    if (r.contains("mode")) d.residency.mode = parse_residency(text(r["mode"], "residency.mode"), "residency.mode");
    if (r.contains("budget")) d.residency.budget_bytes = byte_size(r["budget"], "residency.budget");
    if (r.contains("max_image_bytes"))
      d.residency.max_image_bytes = byte_size(r["max_image_bytes"], "residency.max_image_bytes");
  }
  if (doc.contains("device")) d.device = gpu::parse_device_preference(text(doc["device"], "device"));
  if (doc.contains("blend")) d.blend = parse_blend(text(doc["blend"], "blend"), "blend");
  if (doc.contains("clip")) d.clip = parse_clip_json(doc["clip"], "clip");
  if (doc.contains("effects")) d.effects = parse_effects_json(doc["effects"], "effects");
  if (doc.contains("overlays")) {
    const json& o = doc["overlays"];
    check_keys(o, where + ": overlays", {"scale_bar", "axes", "colorbar", "unit"});
    if (o.contains("scale_bar")) d.overlays.scale_bar = boolean(o["scale_bar"], "overlays.scale_bar");
    if (o.contains("axes")) d.overlays.axes = boolean(o["axes"], "overlays.axes");
    if (o.contains("colorbar")) d.overlays.colorbar = boolean(o["colorbar"], "overlays.colorbar");
    if (o.contains("unit")) d.overlays.unit = parse_length_unit(text(o["unit"], "overlays.unit"), "overlays.unit");
  }
  channels_from_json(doc, where, d.channels);
  validate(d);
  return d;
}

SceneDesc read_scene_file(const std::string& path) {
  const json doc = parse_json(read_json_file(path, "scene file"), "scene " + path);
  SceneDesc d = scene_desc_from_json(doc, std::filesystem::absolute(path).parent_path(), "scene " + path);
  d.file = path;
  return d;
}

json to_json(const SceneDesc& d) {
  json doc = json::object();
  if (!d.description.empty()) doc["description"] = d.description;
  json volume = json::object();
  if (!d.volume.path.empty())
    volume["path"] = zarr::is_url(d.volume.path) ? d.volume.path
                                                 : std::filesystem::absolute(d.volume.path).lexically_normal().string();
  if (d.volume.dims) volume["dims"] = {(*d.volume.dims)[0], (*d.volume.dims)[1], (*d.volume.dims)[2]};
  if (d.volume.type) volume["type"] = std::string(voxel_type_name(*d.volume.type));
  if (d.volume.spacing) volume["spacing"] = vec_json(*d.volume.spacing);
  if (d.volume.range) volume["range"] = {d.volume.range->first, d.volume.range->second};
  if (!volume.empty()) doc["volume"] = volume;
  if (d.tf) doc["transfer_function"] = points_json(*d.tf);
  json camera = json::object();
  if (d.camera.view) camera["view"] = *d.camera.view;
  if (d.camera.eye) camera["eye"] = vec_json(*d.camera.eye);
  if (d.camera.at) camera["at"] = vec_json(*d.camera.at);
  if (d.camera.up) camera["up"] = vec_json(*d.camera.up);
  if (d.camera.fov) camera["fov"] = *d.camera.fov;
  if (d.camera.ortho) camera["ortho"] = *d.camera.ortho;
  if (d.camera.ortho_height) camera["ortho_height"] = *d.camera.ortho_height;
  if (!camera.empty()) doc["camera"] = camera;
  if (d.width && d.height) doc["image"] = {{"width", *d.width}, {"height", *d.height}};
  const QualityDesc& q = d.quality;
  json quality = json::object();
  if (q.sampling) quality["sampling"] = *q.sampling;
  if (q.ess) quality["ess"] = q.ess->is_auto() ? "auto" : ess_mode_name(*q.ess->fixed);
  if (q.filter) quality["filter"] = q.filter->is_auto() ? "auto" : filter_name(*q.filter->fixed);
  if (q.cells) quality["cells"] = cells_name(*q.cells);
  if (q.block) quality["block"] = *q.block;
  if (q.ert) quality["ert"] = *q.ert;
  if (q.ert_threshold) quality["ert_threshold"] = *q.ert_threshold;
  if (q.opacity_table) quality["opacity_correction"] = *q.opacity_table ? "table" : "exact";
  if (!quality.empty()) doc["quality"] = quality;
  json residency = json::object();
  if (d.residency.mode) residency["mode"] = residency_name(*d.residency.mode);
  if (d.residency.budget_bytes) residency["budget"] = *d.residency.budget_bytes;
  if (d.residency.max_image_bytes) residency["max_image_bytes"] = *d.residency.max_image_bytes;
  if (!residency.empty()) doc["residency"] = residency;
  if (d.device) doc["device"] = gpu::device_preference_name(*d.device);
  if (d.blend) doc["blend"] = blend_text(*d.blend);
  channels_to_json(d.channels, doc);
  if (d.clip.box || d.clip.planes) doc["clip"] = clip_json(d.clip);
  if (d.effects || d.effect_overrides.any()) doc["effects"] = effects_json(effective_effects(d));
  json overlays = json::object();
  if (d.overlays.scale_bar) overlays["scale_bar"] = *d.overlays.scale_bar;
  if (d.overlays.axes) overlays["axes"] = *d.overlays.axes;
  if (d.overlays.colorbar) overlays["colorbar"] = *d.overlays.colorbar;
  if (d.overlays.unit) overlays["unit"] = length_unit_name(*d.overlays.unit);
  if (!overlays.empty()) doc["overlays"] = overlays;
  return doc;
}

}  // namespace sparsecast
