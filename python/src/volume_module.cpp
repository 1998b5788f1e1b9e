// sparsecast.open, Volume and Level as Python classes (volume.hpp has the C++ side).
#include <pybind11/stl.h>

#include "core/channel.hpp"
#include "core/voxel_type.hpp"
#include "util/error.hpp"
#include "volume.hpp"

namespace sparsecast::py {
namespace {

// (z, y, x): numpy's order, napari's `scale` and `translate`.
pyb::tuple zyx(const Vec3& v) { return pyb::make_tuple(v.z, v.y, v.x); }

// The channels as shown: the file's name, colour and window, else the label "channel I", the
// palette (core/channel.hpp, napari's) and the channel's value range.
pyb::list channel_list(const Volume& v) {
  pyb::list out;
  for (uint32_t c = 0; c < v.channels; ++c) {
    ChannelDisplay d = v.reader ? v.reader->channels()[c] : v.source->display()[c];
    std::pair<double, double> range{0, 0};
    if (v.reader) {
      range = v.reader->channel_range(c);
    } else {
      range = value_range(v.source->channel(c));
    }
    const Vec3 color = d.color.value_or(default_channel_color(c, v.channels));
    const auto window = d.window.value_or(range);
    pyb::dict e;
    e["index"] = c;
    e["name"] = channel_label(d, c);
    e["color"] = pyb::make_tuple(color.x, color.y, color.z);
    e["window"] = pyb::make_tuple(window.first, window.second);
    e["range"] = pyb::make_tuple(range.first, range.second);
    e["visible"] = d.visible;
    out.append(e);
  }
  return out;
}

pyb::object as_array(const Level& level, pyb::object dtype) {
  pyb::object a = level.getitem(pyb::ellipsis());
  if (!dtype.is_none()) a = a.attr("astype")(dtype, pyb::arg("copy") = false);
  return a;
}

}  // namespace

void add_volume(pyb::module_& m) {
  pyb::class_<Level>(m, "Level", R"(One pyramid level of a Volume: a lazy array-like, (z, y, x) or (c, z, y, x).

Indexing with integers, slices and ``...`` (numpy's basic indexing) reads only the bricks the
selection touches and returns a numpy array; ``numpy.asarray(level)`` reads all of it.
``dask.array.from_array(level)`` and napari's multiscale layers take it as it is.)")
      .def_property_readonly("shape", [](const Level& l) { return pyb::tuple(pyb::cast(l.shape())); })
      .def_property_readonly("dtype", [](const Level& l) { return dtype_of(l.type); })
      .def_property_readonly("ndim", [](const Level& l) { return l.shape().size(); })
      .def_property_readonly("size", [](const Level& l) {
        size_t n = 1;
        for (ssize_t s : l.shape()) n *= size_t(s);
        return n;
      })
      .def_property_readonly("nbytes", [](const Level& l) {
        size_t n = voxel_size(l.type);
        for (ssize_t s : l.shape()) n *= size_t(s);
        return n;
      })
      .def_property_readonly("chunks", [](const Level& l) {
        // The .scv brick shape (dask's default chunking follows it); other formats: whole slices.
        const Dims b = l.reader ? l.reader->header().brick : Dims{l.dims[0], l.dims[1], 1};
        std::vector<ssize_t> c{ssize_t(std::min(b[2], l.dims[2])), ssize_t(std::min(b[1], l.dims[1])),
                               ssize_t(std::min(b[0], l.dims[0]))};
        if (l.channels > 1) c.insert(c.begin(), 1);
        return pyb::tuple(pyb::cast(c));
      }, "The natural chunk shape: one brick of the .scv file (a channel at a time).")
      .def_property_readonly("level", [](const Level& l) { return l.level; }, "Pyramid level (0: full resolution).")
      .def("__len__", [](const Level& l) { return l.shape()[0]; })
      .def("__getitem__", &Level::getitem)
      .def("__array__", &as_array, pyb::arg("dtype") = pyb::none())
      .def("__repr__", [](const Level& l) {
        std::string s;
        for (ssize_t d : l.shape()) s += (s.empty() ? "" : ", ") + std::to_string(d);
        return "<sparsecast.Level " + std::to_string(l.level) + " shape=(" + s + ") dtype=" +
               std::string(voxel_type_name(l.type)) + ">";
      });

  pyb::class_<Volume>(m, "Volume", R"(A volume opened by sparsecast.open: metadata and its pyramid levels.

Axes follow numpy: ``shape``, ``spacing`` and ``origin`` are (z, y, x); a volume of several
channels has shape (c, z, y, x). ``levels[0]`` is the full resolution.)")
      .def_readonly("path", &Volume::path)
      .def_readonly("format", &Volume::format, "'scv' for a brick file, else what the reader says of the file.")
      .def_property_readonly("shape", [](const Volume& v) { return pyb::tuple(pyb::cast(v.levels[0].shape())); })
      .def_property_readonly("dtype", [](const Volume& v) { return dtype_of(v.info.type); })
      .def_property_readonly("ndim", [](const Volume& v) { return v.levels[0].shape().size(); })
      .def_property_readonly("spacing", [](const Volume& v) { return zyx(v.info.spacing); },
                             "World size of a voxel, (z, y, x).")
      .def_property_readonly("origin", [](const Volume& v) { return zyx(v.info.origin); },
                             "World position of voxel (0, 0, 0)'s corner, (z, y, x).")
      .def_property_readonly("channels", &channel_list,
                             "One dict per channel: index, name, color (r, g, b in [0, 1]), window (lo, hi), range "
                             "(the channel's finite min and max), visible.")
      .def_property_readonly("value_range", [](const Volume& v) {
        if (v.reader) return pyb::make_tuple(v.reader->header().value_min, v.reader->header().value_max);
        double lo = 0, hi = 0;
        for (uint32_t c = 0; c < v.channels; ++c) {
          const auto r = value_range(v.source->channel(c));
          lo = c ? std::min(lo, r.first) : r.first, hi = c ? std::max(hi, r.second) : r.second;
        }
        return pyb::make_tuple(lo, hi);
      }, "Smallest and largest finite value over every channel.")
      .def_property_readonly("levels", [](const Volume& v) { return v.levels; },
                             "The pyramid, finest first: lazy array-likes (Level).")
      .def_property_readonly("metadata", [](const Volume& v) -> pyb::object {
        if (!v.reader) return pyb::none();
        return pyb::module_::import("json").attr("loads")(v.reader->metadata());
      }, "A brick file's JSON metadata (source, channels, ...); None for other formats.")
      .def("__getitem__", [](const Volume& v, pyb::object key) { return v.levels[0].getitem(key); })
      .def("__array__", [](const Volume& v, pyb::object dtype) { return as_array(v.levels[0], dtype); },
           pyb::arg("dtype") = pyb::none())
      .def("__repr__", [](const Volume& v) {
        std::string s;
        for (ssize_t d : v.levels[0].shape()) s += (s.empty() ? "" : ", ") + std::to_string(d);
        return "<sparsecast.Volume '" + v.path + "' shape=(" + s + ") dtype=" + std::string(voxel_type_name(v.info.type)) +
               " levels=" + std::to_string(v.levels.size()) + ">";
      });

  m.def("_open", [](const std::string& path, pyb::dict options) {
    RawReadOptions o;
    for (auto [key, value] : options) {
      const std::string k = key.cast<std::string>();
      if (value.is_none()) continue;
      if (k == "dims") {
        const auto zyx = value.cast<std::vector<long long>>();
        if (zyx.size() != 3) throw Error("open(): dims must be (z, y, x)");
        for (long long d : zyx)
          if (d < 1 || d > 2147483647LL) throw Error("open(): dims must be positive integers");
        o.dims = Dims{uint32_t(zyx[2]), uint32_t(zyx[1]), uint32_t(zyx[0])};
      } else if (k == "dtype") {
        o.type = voxel_type_of(pyb::dtype::from_args(pyb::reinterpret_borrow<pyb::object>(value)), "open()");
      } else if (k == "spacing") {
        const auto s = value.cast<std::vector<double>>();
        if (s.size() != 3 || !(s[0] > 0 && s[1] > 0 && s[2] > 0)) throw Error("open(): spacing must be (z, y, x), positive");
        o.spacing = {s[2], s[1], s[0]};
      } else if (k == "channel") {
        o.channel = value.cast<uint32_t>();
      } else if (k == "timepoint") {
        o.timepoint = value.cast<uint32_t>();
      } else if (k == "level") {
        o.level = value.cast<uint32_t>();
      } else if (k == "allow_truncated") {
        o.allow_truncated = value.cast<bool>();
      } else {
        throw pyb::type_error("open() got an unexpected keyword argument '" + k + "'");
      }
    }
    return open_volume(path, o);
  });
}

}  // namespace sparsecast::py
