// The extension module sparsecast._sparsecast (the package sparsecast re-exports it): a room above
// scene and app (docs/architecture.md). Errors: sparsecast::Error becomes sparsecast.Error, a
// RuntimeError subclass, with the command line's one-line message.
#include <cmath>

#include "py_common.hpp"
#include "util/error.hpp"

namespace sparsecast::py {

nlohmann::json to_json(pyb::handle v, const std::string& where) {
  if (v.is_none()) return nullptr;
  if (pyb::isinstance<pyb::bool_>(v)) return v.cast<bool>();
  if (pyb::isinstance<pyb::int_>(v)) {
    // Python ints are unbounded: beyond 64 bits a number the scene parser range-checks as a double.
    try {
      return v.cast<long long>();
    } catch (const pyb::cast_error&) {
      return v.cast<double>();
    }
  }
  if (pyb::isinstance<pyb::float_>(v)) return v.cast<double>();
  if (pyb::isinstance<pyb::str>(v)) return v.cast<std::string>();
  if (pyb::isinstance<pyb::dict>(v)) {
    nlohmann::json o = nlohmann::json::object();
    for (auto [key, value] : v.cast<pyb::dict>()) {
      if (!pyb::isinstance<pyb::str>(key)) throw Error(where + ": keys must be strings");
      const std::string k = key.cast<std::string>();
      o[k] = to_json(value, where + "." + k);
    }
    return o;
  }
  // numpy scalars and arrays: by their Python value (tolist()).
  if (pyb::hasattr(v, "tolist") && pyb::hasattr(v, "dtype")) return to_json(v.attr("tolist")(), where);
  if (pyb::isinstance<pyb::list>(v) || pyb::isinstance<pyb::tuple>(v)) {
    nlohmann::json a = nlohmann::json::array();
    size_t i = 0;
    for (pyb::handle item : v) a.push_back(to_json(item, where + "[" + std::to_string(i++) + "]"));
    return a;
  }
  throw Error(where + ": " + std::string(pyb::str(v.get_type().attr("__name__"))) +
              " is not a value of the scene file's form (numbers, strings, booleans, lists, dicts)");
}

pyb::object from_json(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::null: return pyb::none();
    case nlohmann::json::value_t::boolean: return pyb::bool_(j.get<bool>());
    case nlohmann::json::value_t::number_integer: return pyb::int_(j.get<long long>());
    case nlohmann::json::value_t::number_unsigned: return pyb::int_(j.get<unsigned long long>());
    case nlohmann::json::value_t::number_float: return pyb::float_(j.get<double>());
    case nlohmann::json::value_t::string: return pyb::str(j.get<std::string>());
    case nlohmann::json::value_t::array: {
      pyb::list l;
      for (const auto& e : j) l.append(from_json(e));
      return std::move(l);
    }
    case nlohmann::json::value_t::object: {
      pyb::dict d;
      for (const auto& [k, e] : j.items()) d[pyb::str(k)] = from_json(e);
      return std::move(d);
    }
    default: return pyb::none();
  }
}

pyb::dtype dtype_of(VoxelType type) {
  switch (type) {
    case VoxelType::UInt8: return pyb::dtype::of<uint8_t>();
    case VoxelType::UInt16: return pyb::dtype::of<uint16_t>();
    case VoxelType::Int16: return pyb::dtype::of<int16_t>();
    case VoxelType::Float32: return pyb::dtype::of<float>();
  }
  return pyb::dtype::of<uint8_t>();
}

VoxelType voxel_type_of(const pyb::dtype& dtype, const std::string& where) {
  const char kind = dtype.kind();
  const ssize_t size = dtype.itemsize();
  if (kind == 'u' && size == 1) return VoxelType::UInt8;
  if (kind == 'u' && size == 2) return VoxelType::UInt16;
  if (kind == 'i' && size == 2) return VoxelType::Int16;
  if (kind == 'f' && size == 4) return VoxelType::Float32;
  throw Error(where + ": dtype " + std::string(pyb::str(pyb::handle(dtype))) +
              " is not a voxel type of sparsecast (uint8, uint16, int16, float32; convert with .astype())");
}

}  // namespace sparsecast::py

PYBIND11_MODULE(_sparsecast, m) {
  namespace py = sparsecast::py;
  m.doc() = "sparsecast's C++ core: volumes, the scene layer's renderer, convert and export (see the package sparsecast)";
  static pybind11::exception<sparsecast::Error> error(m, "Error", PyExc_RuntimeError);
  error.attr("__doc__") = "A sparsecast failure (bad input, a missing device, an I/O error) with a one-line message.";
  pybind11::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const sparsecast::Error& e) {
      PyErr_SetString(error.ptr(), e.what());
    }
  });
  py::add_volume(m);
  py::add_render(m);
  py::add_jobs(m);
}
