#pragma once
// JSON field access shared by the Zarr metadata readers (zarr_metadata.cpp, zarr_multiscales.cpp):
// a missing member or a wrong type is an Error naming `what` (the file and the field).
#include <string>

#include <nlohmann/json.hpp>

#include "util/error.hpp"

namespace sparsecast::zarr::json_field {

inline const nlohmann::json& member(const nlohmann::json& j, const char* key, const std::string& what) {
  if (!j.is_object() || !j.contains(key)) throw Error(what + " has no \"" + key + "\"");
  return j[key];
}

inline std::string string_of(const nlohmann::json& v, const std::string& what) {
  if (!v.is_string()) throw Error(what + " is not a string");
  return v.get<std::string>();
}

}  // namespace sparsecast::zarr::json_field
