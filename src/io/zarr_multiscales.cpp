// OME-NGFF multiscales metadata (v0.4 `.zattrs`, v0.5 `attributes.ome`): parsed for the reader
// (zarr_open.cpp) and written for the writer (convert/zarr_writer.cpp), in this one place.
#include <filesystem>

#include "util/error.hpp"
#include "io/zarr_json.hpp"
#include "io/zarr_metadata.hpp"

namespace sparsecast::zarr {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;
using json_field::member;
using json_field::string_of;

// Applies NGFF coordinateTransformations (scale, then translation) to (s, t).
void apply_transforms(const json& list, std::vector<double>& s, std::vector<double>& t, const std::string& what) {
  if (!list.is_array()) throw Error(what + ": coordinateTransformations is not a list");
  for (const json& tr : list) {
    const std::string type = string_of(member(tr, "type", what + " transformation"), what + " transformation type");
    if (type == "identity") continue;
    if (tr.contains("path")) throw Error(what + ": transformations stored in files (\"path\") are not supported");
    if (type != "scale" && type != "translation")
      throw Error(what + ": transformation \"" + type + "\" is not supported (scale, translation)");
    const json& v = member(tr, type.c_str(), what + " " + type);
    if (!v.is_array()) throw Error(what + ": " + type + " is not a list");
    if (s.empty()) {
      s.assign(v.size(), 1.0);
      t.assign(v.size(), 0.0);
    }
    if (v.size() != s.size())
      throw Error(what + ": a " + type + " has " + std::to_string(v.size()) + " values for " +
                  std::to_string(s.size()) + " axes");
    for (size_t k = 0; k < v.size(); ++k) {
      if (!v[k].is_number() || !std::isfinite(v[k].get<double>()))
        throw Error(what + ": a " + type + " value is not a finite number");
      const double x = v[k].get<double>();
      if (type == "scale") {
        s[k] *= x;
        t[k] *= x;
      } else {
        t[k] += x;
      }
    }
  }
}

}  // namespace

std::optional<Multiscale> parse_multiscales(const json& attributes, const std::string& what) {
  const json* list = nullptr;
  std::string version;
  if (attributes.contains("ome") && attributes["ome"].is_object()) {
    const json& ome = attributes["ome"];
    if (ome.contains("version") && ome["version"].is_string()) version = ome["version"].get<std::string>();
    if (ome.contains("multiscales")) list = &ome["multiscales"];
  }
  if (!list && attributes.contains("multiscales")) list = &attributes["multiscales"];
  if (!list) return std::nullopt;
  if (!list->is_array() || list->empty()) throw Error(what + ": multiscales is not a non-empty list");
  const json& ms = (*list)[0];
  if (!ms.is_object()) throw Error(what + ": multiscales[0] is not an object");
  Multiscale out;
  out.version = ms.contains("version") && ms["version"].is_string() ? ms["version"].get<std::string>() : version;
  if (ms.contains("name") && ms["name"].is_string()) out.name = ms["name"].get<std::string>();
  if (ms.contains("type") && ms["type"].is_string()) out.type = ms["type"].get<std::string>();
  if (ms.contains("metadata") && ms["metadata"].is_object()) out.metadata = ms["metadata"];
  if (ms.contains("axes")) {
    if (!ms["axes"].is_array()) throw Error(what + ": axes is not a list");
    for (const json& a : ms["axes"]) {
      Axis axis;
      if (a.is_string()) {
        axis.name = a.get<std::string>();  // NGFF 0.3: names only
      } else {
        axis.name = string_of(member(a, "name", what + " axis"), what + " axis name");
        if (a.contains("type") && a["type"].is_string()) axis.type = a["type"].get<std::string>();
        if (a.contains("unit") && a["unit"].is_string()) axis.unit = a["unit"].get<std::string>();
      }
      out.axes.push_back(axis);
    }
  }
  const json& datasets = member(ms, "datasets", what + " multiscales[0]");
  if (!datasets.is_array() || datasets.empty()) throw Error(what + ": datasets is not a non-empty list");
  for (size_t i = 0; i < datasets.size(); ++i) {
    const std::string where = what + " datasets[" + std::to_string(i) + "]";
    const std::string p = string_of(member(datasets[i], "path", where), where + " path");
    // A dataset is a directory below the group: no absolute paths, no way out of it.
    const fs::path rel(p);
    bool escapes = p.empty() || rel.is_absolute();
    for (const auto& part : rel) escapes = escapes || part == "..";
    if (escapes) throw Error(where + ": path \"" + p + "\" is not inside the group");
    out.paths.push_back(p);
    std::vector<double> s, t;
    if (!out.axes.empty()) {
      s.assign(out.axes.size(), 1.0);
      t.assign(out.axes.size(), 0.0);
    }
    if (datasets[i].contains("coordinateTransformations"))
      apply_transforms(datasets[i]["coordinateTransformations"], s, t, where);
    if (ms.contains("coordinateTransformations")) apply_transforms(ms["coordinateTransformations"], s, t, where);
    out.scale.push_back(s);
    out.translation.push_back(t);
  }
  return out;
}

nlohmann::json multiscales_attributes(const Multiscale& m) {
  if (m.version != "0.4" && m.version != "0.5")
    throw Error("internal error: OME-NGFF version \"" + m.version + "\" is not written (0.4 or 0.5)");
  if (m.scale.size() != m.paths.size() || m.translation.size() != m.paths.size())
    throw Error("internal error: a multiscale dataset without its scale and translation");
  json axes = json::array();
  for (const Axis& a : m.axes) {
    json axis = {{"name", a.name}};
    if (!a.type.empty()) axis["type"] = a.type;
    if (!a.unit.empty()) axis["unit"] = a.unit;
    axes.push_back(axis);
  }
  json datasets = json::array();
  for (size_t i = 0; i < m.paths.size(); ++i)
    datasets.push_back({{"path", m.paths[i]},
                        {"coordinateTransformations",
                         json::array({{{"type", "scale"}, {"scale", m.scale[i]}},
                                      {{"type", "translation"}, {"translation", m.translation[i]}}})}});
  json ms = {{"name", m.name}, {"axes", axes}, {"datasets", datasets}};
  if (!m.type.empty()) ms["type"] = m.type;
  if (!m.metadata.is_null()) ms["metadata"] = m.metadata;
  if (m.version == "0.4") {
    ms["version"] = "0.4";
    return {{"multiscales", json::array({ms})}};
  }
  return {{"ome", {{"version", "0.5"}, {"multiscales", json::array({ms})}}}};  // 0.5: the version moved up
}

}  // namespace sparsecast::zarr
