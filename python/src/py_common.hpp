#pragma once
// Shared by the binding's files (python/src): the JSON bridge, the numpy dtype of each voxel type,
// and each file's part of the module.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <nlohmann/json.hpp>
#include <string>

#include "core/volume.hpp"

namespace sparsecast::py {

namespace pyb = pybind11;

// A Python value of the scene file's form (dict, list, tuple, str, bool, int, float, None, numpy
// scalars and arrays) as JSON, so that keyword arguments reach the one scene parser
// (scene_desc_from_json) as the typed values a scene file holds; anything else is an Error naming
// `where`.
nlohmann::json to_json(pyb::handle value, const std::string& where);
pyb::object from_json(const nlohmann::json& value);

// numpy's dtype for a voxel type, and back (an Error for dtypes sparsecast does not store).
pyb::dtype dtype_of(VoxelType type);
VoxelType voxel_type_of(const pyb::dtype& dtype, const std::string& where);

void add_volume(pyb::module_& m);  // volume.cpp: open, Volume, Level
void add_render(pyb::module_& m);  // render.cpp: Scene, render, Renderer
void add_jobs(pyb::module_& m);    // jobs.cpp: convert, export

}  // namespace sparsecast::py
