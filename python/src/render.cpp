// sparsecast.Scene, render and Renderer: the scene layer (src/scene) from Python. Keyword
// arguments become the scene file's form (sparsecast/_options.py), parsed by the one scene parser,
// so every option is the same typed value, with the same checks and messages, as on the command
// line; the volume comes from a path, a Volume or a numpy array (load_scene's in-memory form).
#include <pybind11/stl.h>

#include <chrono>
#include <filesystem>
#include <cstring>
#include <optional>
#include <set>

#include "app/cli_common.hpp"
#include "core/image.hpp"
#include "core/overlay.hpp"
#include "scene/overlays.hpp"
#include "scene/scene.hpp"
#include "scene/scene_desc.hpp"
#include "scene/scene_renderer.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "volume.hpp"

namespace sparsecast::py {
namespace {

using nlohmann::json;

struct PyScene {
  SceneDesc desc;
};

// The effect switches (sparsecast/_options.py's "_overrides"), typed as the command line's.
EffectOverrides overrides_of(pyb::dict o) {
  EffectOverrides e;
  if (o.contains("shading")) {
    if (!pyb::isinstance<pyb::bool_>(o["shading"])) throw Error("shading must be True or False");
    e.shading = o["shading"].cast<bool>();
  }
  if (o.contains("jitter")) {
    pyb::object j = o["jitter"];
    if (pyb::isinstance<pyb::bool_>(j)) {
      e.jitter = JitterChoice{j.cast<bool>(), false, 1};
    } else if (pyb::isinstance<pyb::int_>(j)) {
      const long long seed = j.cast<long long>();
      if (seed < 0 || seed > 0xffffffffLL) throw Error("jitter must be True, False or a seed in [0, 2^32)");
      e.jitter = JitterChoice{true, true, uint32_t(seed)};
    } else {
      throw Error("jitter must be True, False or a seed in [0, 2^32)");
    }
  }
  if (o.contains("gradient_opacity")) {
    pyb::object g = o["gradient_opacity"];
    std::vector<std::array<double, 2>> points;
    if (!(pyb::isinstance<pyb::bool_>(g) && !g.cast<bool>())) {
      for (pyb::handle p : g) {
        const auto v = p.cast<std::vector<double>>();
        if (v.size() != 2) throw Error("gradient_opacity must be False or [(magnitude, factor), ...]");
        points.push_back({v[0], v[1]});
      }
      if (points.empty()) throw Error("gradient_opacity must be False or [(magnitude, factor), ...]");
    }
    e.gradient_points = points;
  }
  return e;
}

// Keyword arguments -> SceneDesc, through the scene file's form and its parser.
SceneDesc desc_of(const pyb::dict& kwargs, const std::string& where) {
  pyb::dict d = pyb::module_::import("sparsecast._options").attr("scene_dict")(kwargs, where);
  EffectOverrides overrides;
  if (d.contains("_overrides")) overrides = overrides_of(d.attr("pop")("_overrides"));
  SceneDesc desc = scene_desc_from_json(to_json(d, where), std::filesystem::current_path(), where);
  desc.effect_overrides = overrides;
  return desc;
}

// A numpy array (z, y, x) as a DenseVolume: one copy, made without the GIL (from a C-order array
// of native byte order; numpy converts other layouts first).
DenseVolume volume_of_array(pyb::array a, const std::string& where) {
  if (a.ndim() != 3)
    throw Error(where + ": a numpy volume is (z, y, x); this one has " + std::to_string(a.ndim()) +
                " dimensions (several channels: convert them to a .scv file, sparsecast.convert)");
  DenseVolume v;
  v.info.type = voxel_type_of(a.dtype(), where);
  if (a.dtype().attr("byteorder").cast<std::string>() == ">")
    a = a.attr("astype")(a.dtype().attr("newbyteorder")("="));
  const pyb::array c = pyb::array::ensure(a, pyb::array::c_style);
  if (!c) throw pyb::error_already_set();
  for (int k = 0; k < 3; ++k)
    if (c.shape(k) < 1 || c.shape(k) > 2147483647)
      throw Error(where + ": every axis of the volume needs 1 to 2^31 - 1 voxels");
  v.info.dims = {uint32_t(c.shape(2)), uint32_t(c.shape(1)), uint32_t(c.shape(0))};
  v.info.spacing = {1, 1, 1};
  {
    pyb::gil_scoped_release release;
    v.data.resize(v.info.byte_size());
    std::memcpy(v.data.data(), c.data(), v.data.size());
  }
  return v;
}

// What render and Renderer draw: the description (kwargs over `scene`) and, for a numpy array or
// a Volume held in memory, the voxels.
struct Request {
  SceneDesc desc;
  std::optional<DenseVolume> memory;
};

Request request_of(pyb::object source, pyb::kwargs kwargs, const std::string& where) {
  std::optional<SceneDesc> base;
  pyb::dict kw = kwargs;
  if (kw.contains("scene")) {
    pyb::object s = kw.attr("pop")("scene");
    if (!s.is_none()) base = s.cast<const PyScene&>().desc;
  }
  Request r;
  SceneDesc over = desc_of(kw, where);
  const pyb::object fspath = pyb::module_::import("os").attr("fspath");
  if (source.is_none()) {
    if (!base) throw Error(where + ": no volume: give a path, a Volume, a numpy array or a scene with volume.path");
  } else if (pyb::isinstance<pyb::str>(source) || pyb::hasattr(source, "__fspath__")) {
    over.volume.path = fspath(source).cast<std::string>();
  } else if (pyb::isinstance<Volume>(source)) {
    const Volume& v = source.cast<const Volume&>();
    if (v.reader) {
      over.volume.path = v.path;
    } else {
      if (v.channels > 1) throw Error(where + ": several channels in memory are not drawn yet: convert to .scv first");
      DenseVolume copy;
      {
        pyb::gil_scoped_release release;
        copy = v.source->channel(0);
      }
      copy.info.spacing = v.info.spacing;
      r.memory = std::move(copy);
    }
  } else if (pyb::isinstance<pyb::array>(source) || pyb::hasattr(source, "__array__")) {
    r.memory = volume_of_array(pyb::array::ensure(source), where);
  } else {
    throw Error(where + ": the source must be a path, a sparsecast.Volume or a numpy array, not " +
                std::string(pyb::str(source.get_type().attr("__name__"))));
  }
  r.desc = base ? merge(over, *base) : over;
  if (r.memory) {  // the array is the volume: a path, dims or type from the scene do not apply
    r.desc.volume.path.clear();
    r.desc.volume.dims.reset(), r.desc.volume.type.reset();
  }
  validate(r.desc);
  return r;
}

Scene load(Request& r) {
  pyb::gil_scoped_release release;
  return r.memory ? load_scene_from_memory(r.desc, std::move(*r.memory)) : load_scene(r.desc, {});
}

}  // namespace

// quantize_channel (core/image.cpp) in a form the compiler vectorises: for c in (0, 1), p = c * 255
// is the same float product, in [0, 255]; double(p) + 0.5 is exact (p has 24 significant bits and
// is below 2^8, a double holds 53), and truncating a positive double is floor, so the result is
// floor(p + 0.5) = lround(p), p >= 0: what quantize_channel returns. NaN fails c > 0 in both.
// Tested against quantize_channel around every rounding boundary (test_render.py).
void quantize_channels(const float* src, uint8_t* dst, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    const float c = src[i];
    const float p = c * 255.0f;
    const uint8_t q = uint8_t(int32_t(double(p) + 0.5));
    dst[i] = !(c > 0.0f) ? uint8_t(0) : c >= 1.0f ? uint8_t(255) : q;
  }
}

namespace {

// The frame as 8-bit RGBA, (h, w, 4): each channel as the PNG stores its colours
// (quantize_channel: round(clamp(c, 0, 1) * 255); colours premultiplied, over black).
pyb::array_t<uint8_t> rgba8(const ImageRGBA& image) {
  pyb::array_t<uint8_t> out({ssize_t(image.height), ssize_t(image.width), ssize_t(4)});
  uint8_t* dst = out.mutable_data();
  const float* src = image.pixels.data();
  pyb::gil_scoped_release release;
  // One thread: about 1 ms for 512 x 512 (vectorised), and TBB's workers, which spin a while
  // after a parallel loop, would take the cores from the device's threads at the next frame.
  quantize_channels(src, dst, image.pixels.size());
  return out;
}

class PyRenderer {
 public:
  explicit PyRenderer(Request request) {
    scene_ = load(request);
    pyb::gil_scoped_release release;
    gpu_ = std::make_unique<SceneRenderer>(scene_);
  }

  pyb::array_t<uint8_t> render() {
    {
      pyb::gil_scoped_release release;
      draw();
    }
    return rgba8(image_);
  }

  // The same frame `frames` times from C++ alone (wall-clock ms each, the image read back as
  // render() reads it): the baseline a Python loop over render() is compared with.
  std::vector<double> time_render(unsigned frames) {
    pyb::gil_scoped_release release;
    std::vector<double> ms;
    for (unsigned i = 0; i < frames; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      draw();
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    return ms;
  }

  void set_view(pyb::kwargs kwargs) {
    pyb::dict kw;
    for (auto [k, v] : kwargs) {
      const std::string key = k.cast<std::string>();
      static const std::set<std::string> camera{"view", "eye", "at", "up", "fov", "ortho", "ortho_height"};
      if (!camera.count(key)) throw pyb::type_error("set_view() got an unexpected keyword argument '" + key + "'");
      kw[k] = v;
    }
    const SceneDesc d = desc_of(kw, "set_view()");
    const Camera camera = build_camera(d.camera, scene_.info, gpu_->settings);
    const ViewRays rays = gpu_->rays_for(camera, gpu_->settings.width, gpu_->settings.height);  // checks the camera
    pyb::gil_scoped_release release;
    gpu_->rays = rays;
    scene_.camera = camera;
    scene_.desc.camera = d.camera;
    gpu_->set_view(camera);  // a brick file: re-planned, the difference paged before the next frame
  }

  void set_tf(pyb::object tf, std::optional<uint32_t> channel) {
    pyb::dict kw;
    kw["tf"] = tf;
    const SceneDesc d = desc_of(kw, "set_tf()");
    if (scene_.settings.effects.transfer_2d) throw Error("set_tf(): this scene draws a 2D transfer function");
    if (scene_.channels.empty()) {
      if (channel && *channel != 0) throw Error("set_tf(): the volume has one channel (0)");
      scene_.tf = *d.tf;
    } else {
      if (!channel) throw Error("set_tf(): the volume has several channels: say which with channel=");
      bool found = false;
      for (DrawnChannel& c : scene_.channels)
        if (c.index == *channel) c.tf = *d.tf, found = true;
      if (!found) throw Error("set_tf(): channel " + std::to_string(*channel) + " is not drawn");
    }
    build_tables(scene_);
    pyb::gil_scoped_release release;
    gpu_->set_table(scene_.lut);
  }

  void set_size(std::pair<unsigned, unsigned> size) {
    const auto [w, h] = size;
    if (w < 1 || h < 1 || w > 16384 || h > 16384) throw Error("set_size(): width and height must be in [1, 16384]");
    gpu_->settings.width = scene_.settings.width = w;
    gpu_->settings.height = scene_.settings.height = h;
    scene_.desc.width = w, scene_.desc.height = h;
    // An axis view fits the volume to the image: placed again for the new size.
    if (scene_.desc.camera.view) scene_.camera = build_camera(scene_.desc.camera, scene_.info, gpu_->settings);
    gpu_->rays = gpu_->rays_for(scene_.camera, w, h);
  }

  pyb::dict stats(bool counters) {
    json s = {{"device", gpu_->context.device_name()},
              {"width", gpu_->settings.width},
              {"height", gpu_->settings.height},
              {"frames", frames_},
              {"frame_ms", last_ms_},
              {"setup_ms", gpu_->setup_ms},
              {"block", gpu_->block},
              {"distance_map_ms", gpu_->maps.distance_ms},
              {"occupancy_map_ms", gpu_->maps.occupancy_ms}};
    const PipelineKey& ran = gpu_->renderer.last_variant();
    if (frames_) {
      s["ess"] = ess_mode_name(ran.ess);
      s["filter"] = filter_name(ran.filter);
      s["blend"] = blend_mode_name(ran.blend);
      s["cell_skipping"] = ran.cells;
    }
    s.update(residency_json(scene_, *gpu_));
    if (counters) {
      pyb::gil_scoped_release release;
      const FrameCounters c = gpu_->renderer.count(gpu_->rays, gpu_->settings);
      s["samples_per_frame"] = c.volume_samples;
      s["map_samples_per_frame"] = c.map_samples;
      s["skipped_samples_per_frame"] = c.skipped_samples;
      s["samples_per_ray"] = c.rays ? double(c.volume_samples) / double(c.rays) : 0.0;
    }
    return from_json(s);
  }

  PyScene scene() const { return {describe(scene_, gpu_->settings)}; }

 private:
  void draw() {
    const auto t0 = std::chrono::steady_clock::now();
    if (gpu_->stream) gpu_->stream->finish();  // every planned brick resident: the frame is complete
    gpu_->renderer.render(gpu_->rays, gpu_->settings, image_);
    draw_overlays(image_, 0, 0, overlay_inputs(scene_, gpu_->settings));  // as render draws them (off by default)
    last_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ++frames_;
  }

  Scene scene_;  // before gpu_: the renderer and its stream read the scene's reader
  std::unique_ptr<SceneRenderer> gpu_;
  ImageRGBA image_;
  double last_ms_ = 0;
  uint64_t frames_ = 0;
};

}  // namespace

void add_render(pyb::module_& m) {
  pyb::class_<PyScene>(m, "Scene", R"(A scene: the typed description the command line and scene files fill (docs/scenes.md).

``Scene(**options)`` takes render()'s options; ``Scene.load(path)`` reads a scene file,
``save(path)`` writes one (what ``sparsecast render --scene`` reads); ``to_dict()`` gives the
file's form. Passed as ``scene=`` to render() and Renderer(), its options apply where the call's
own keyword arguments leave them out.)")
      .def(pyb::init([](pyb::kwargs kwargs) { return PyScene{desc_of(kwargs, "Scene()")}; }))
      .def_static("load", [](const std::string& path) { return PyScene{read_scene_file(path)}; }, pyb::arg("path"),
                  "Reads a scene file (JSON, docs/scenes.md); paths in it are relative to its folder.")
      .def_static("from_dict", [](pyb::dict doc) {
        return PyScene{scene_desc_from_json(to_json(doc, "scene"), std::filesystem::current_path(), "scene")};
      }, pyb::arg("doc"), "A scene from the scene file's form (a dict as json.load gives).")
      .def("to_dict", [](const PyScene& s) { return from_json(to_json(s.desc)); }, "The scene file's form.")
      .def("save", [](const PyScene& s, const std::string& path) {
        check_output(path, {.inputs = {s.desc.volume.path}});
        const std::string text = app::json_text(to_json(s.desc));
        AtomicFile out(path);
        out.write(text.data(), text.size());
        out.commit();
      }, pyb::arg("path"), "Writes the scene file (through a temporary, renamed when complete).")
      .def_property_readonly("path", [](const PyScene& s) { return s.desc.volume.path; }, "The volume's path ('' if none).")
      .def("__repr__", [](const PyScene& s) { return "<sparsecast.Scene " + to_json(s.desc).dump() + ">"; });

  m.def("render", [](pyb::object source, pyb::kwargs kwargs) {
    Request r = request_of(source, kwargs, "render()");
    Scene scene = load(r);
    ImageRGBA image;
    {
      pyb::gil_scoped_release release;
      SceneRenderer gpu(scene);
      if (gpu.stream) gpu.stream->finish();
      gpu.renderer.render(gpu.rays, gpu.settings, image);
      draw_overlays(image, 0, 0, overlay_inputs(scene, gpu.settings));
    }
    return rgba8(image);
  }, pyb::arg("source") = pyb::none(), "See sparsecast.render.");

  pyb::class_<PyRenderer>(m, "Renderer", R"(A renderer that keeps the device, the volume and its maps across frames.

``Renderer(source, **options)`` takes render()'s arguments; ``set_view``, ``set_tf`` and
``set_size`` change the frame, ``render()`` draws it as a (h, w, 4) uint8 array, ``stats()``
describes it. A brick file streams: a new view pages in the bricks it needs before the frame.)")
      .def(pyb::init([](pyb::object source, pyb::kwargs kwargs) {
             Request r = request_of(source, kwargs, "Renderer()");
             return std::make_unique<PyRenderer>(std::move(r));
           }),
           pyb::arg("source") = pyb::none())
      .def("render", &PyRenderer::render, "Draws the frame: a (height, width, 4) uint8 array (RGB premultiplied over black, alpha).")
      .def("set_view", &PyRenderer::set_view,
           "A new camera: view='+x' ... '-z', or eye/at/up (x, y, z world units), fov, ortho, ortho_height.")
      .def("set_tf", &PyRenderer::set_tf, pyb::arg("tf"), pyb::arg("channel") = pyb::none(),
           "A new transfer function ('ramp:LO:HI', {'points': ...} or [(value, r, g, b, a), ...]); with several "
           "channels, the table of `channel`.")
      .def("set_size", &PyRenderer::set_size, pyb::arg("size"), "A new image size (width, height).")
      .def("stats", &PyRenderer::stats, pyb::arg("counters") = false,
           "The last frame: device, size, frame_ms (wall clock), choices made, residency; counters=True adds the "
           "sample counts (one more frame of the counting shader).")
      .def_property_readonly("scene", &PyRenderer::scene, "The scene as drawn now (a saved scene repeats the frame).")
      .def("_time_render", &PyRenderer::time_render, pyb::arg("frames"));

  // Tests: the fast conversion against core's quantize_channel, value by value.
  m.def("_quantize", [](pyb::array_t<float, pyb::array::c_style | pyb::array::forcecast> a) {
    pyb::array_t<uint8_t> out(a.size());
    quantize_channels(a.data(), out.mutable_data(), size_t(a.size()));
    return out;
  });
  m.def("_quantize_reference", [](pyb::array_t<float, pyb::array::c_style | pyb::array::forcecast> a) {
    pyb::array_t<uint8_t> out(a.size());
    for (ssize_t i = 0; i < a.size(); ++i) out.mutable_data()[i] = quantize_channel(a.data()[i]);
    return out;
  });
}

}  // namespace sparsecast::py
