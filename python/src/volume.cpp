// sparsecast.open: Volume and Level (volume.hpp).
#include "volume.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>

#include "core/channel.hpp"
#include "io/slab_source.hpp"
#include "util/error.hpp"

namespace sparsecast::py {

SourceVolume::SourceVolume(std::string path, RawReadOptions options) : path_(std::move(path)), options_(options) {
  std::unique_ptr<SlabSource> first = open_slab_source(path_, options_);
  info_ = first->info();
  description_ = first->description();
  // One channel asked for (options.channel) or the file has one: that one; else every channel.
  const uint32_t count = options_.channel ? 1 : first->channel_count();
  display_ = options_.channel ? std::vector<ChannelDisplay>(1) : first->channel_display();
  display_.resize(count);
  channels_.resize(count);
}

const DenseVolume& SourceVolume::channel(uint32_t c) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!channels_.at(c)) {
    RawReadOptions o = options_;
    if (display_.size() > 1) o.channel = c;
    std::unique_ptr<SlabSource> source = open_slab_source(path_, o);
    auto v = std::make_unique<DenseVolume>();
    v->info = source->info();
    if (v->info.dims != info_.dims || v->info.type != info_.type)
      throw Error("'" + path_ + "': channel " + std::to_string(c) + " differs from channel 0 in dimensions or type");
    v->data.resize(v->info.byte_size());
    source->read_slices(0, v->info.dims[2], v->data.data());
    channels_[c] = std::move(v);
  }
  return *channels_[c];
}

std::vector<ssize_t> Level::shape() const {
  std::vector<ssize_t> s{ssize_t(dims[2]), ssize_t(dims[1]), ssize_t(dims[0])};
  if (channels > 1) s.insert(s.begin(), ssize_t(channels));
  return s;
}

pyb::array Level::read_box(const std::array<ssize_t, 4>& lo, const std::array<ssize_t, 4>& hi) const {
  const std::array<ssize_t, 4> n{hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], hi[3] - lo[3]};
  pyb::array out(dtype_of(type), std::vector<ssize_t>(n.begin(), n.end()));
  if (n[0] <= 0 || n[1] <= 0 || n[2] <= 0 || n[3] <= 0) return out;
  uint8_t* dst = static_cast<uint8_t*>(out.mutable_data());
  const size_t vs = voxel_size(type);
  // Offset of voxel (c, z, y, x) of the box in `out`, in bytes; every index is inside the box, so
  // the product is below the array's size, which numpy allocated.
  const auto at = [&](ssize_t c, ssize_t z, ssize_t y, ssize_t x) {
    return ((size_t((c - lo[0]) * n[1] + (z - lo[1])) * size_t(n[2]) + size_t(y - lo[2])) * size_t(n[3]) +
            size_t(x - lo[3])) * vs;
  };
  pyb::gil_scoped_release release;  // the reads run on TBB's threads, Python's go on
  if (source) {
    for (ssize_t c = lo[0]; c < hi[0]; ++c) {
      const DenseVolume& v = source->channel(uint32_t(c));
      const size_t W = dims[0], H = dims[1];
      tbb::parallel_for(lo[1], hi[1], [&](ssize_t z) {
        for (ssize_t y = lo[2]; y < hi[2]; ++y)
          std::memcpy(dst + at(c, z, y, lo[3]), v.data.data() + ((size_t(z) * H + size_t(y)) * W + size_t(lo[3])) * vs,
                      size_t(n[3]) * vs);
      });
    }
    return out;
  }
  // A .scv level: every brick the box touches, decoded (CRC-checked) in parallel, its part copied.
  const Dims B = reader->header().brick;
  struct Task {
    uint32_t c, bx, by, bz;
  };
  std::vector<Task> tasks;
  for (ssize_t c = lo[0]; c < hi[0]; ++c)
    for (uint32_t bz = uint32_t(lo[1] / B[2]); bz <= uint32_t((hi[1] - 1) / B[2]); ++bz)
      for (uint32_t by = uint32_t(lo[2] / B[1]); by <= uint32_t((hi[2] - 1) / B[1]); ++by)
        for (uint32_t bx = uint32_t(lo[3] / B[0]); bx <= uint32_t((hi[3] - 1) / B[0]); ++bx)
          tasks.push_back({uint32_t(c), bx, by, bz});
  tbb::parallel_for(size_t(0), tasks.size(), [&](size_t t) {
    const Task& k = tasks[t];
    const std::vector<uint8_t> brick = reader->read_brick(level, k.bx, k.by, k.bz, k.c);
    // The brick's origin and clipped shape in the level (formats/scv.md: bricks at the edge are cut).
    const ssize_t ox = ssize_t(k.bx) * B[0], oy = ssize_t(k.by) * B[1], oz = ssize_t(k.bz) * B[2];
    const ssize_t wx = std::min<ssize_t>(B[0], dims[0] - ox), wy = std::min<ssize_t>(B[1], dims[1] - oy);
    const ssize_t wz = std::min<ssize_t>(B[2], dims[2] - oz);
    const ssize_t xs = std::max(lo[3], ox), xe = std::min(hi[3], ox + wx);
    const ssize_t ys = std::max(lo[2], oy), ye = std::min(hi[2], oy + wy);
    const ssize_t zs = std::max(lo[1], oz), ze = std::min(hi[1], oz + wz);
    if (brick.size() != size_t(wx * wy * wz) * vs) throw Error("internal error: a brick of an unexpected size");
    for (ssize_t z = zs; z < ze; ++z)
      for (ssize_t y = ys; y < ye; ++y)
        std::memcpy(dst + at(k.c, z, y, xs), brick.data() + (size_t((z - oz) * wy + (y - oy)) * wx + (xs - ox)) * vs,
                    size_t(xe - xs) * vs);
  });
  return out;
}

pyb::object Level::getitem(pyb::object key) const {
  // numpy's basic indexing: integers, slices and one Ellipsis, per axis of shape(); the box they
  // span is read, then numpy applies the steps and drops the integer axes on it.
  std::vector<pyb::object> items;
  if (pyb::isinstance<pyb::tuple>(key)) {
    for (pyb::handle h : key) items.push_back(pyb::reinterpret_borrow<pyb::object>(h));
  } else {
    items.push_back(key);
  }
  const std::vector<ssize_t> sh = shape();
  const size_t ndim = sh.size();
  size_t given = 0, ellipses = 0;
  for (const auto& it : items) (it.is(pyb::ellipsis()) ? ellipses : given) += 1;
  if (ellipses > 1) throw pyb::index_error("an index can only have a single ellipsis ('...')");
  if (given > ndim) throw pyb::index_error("too many indices: the level has " + std::to_string(ndim) + " dimensions");
  std::vector<pyb::object> full;
  for (const auto& it : items) {
    if (it.is(pyb::ellipsis())) {
      for (size_t k = 0; k < ndim - given; ++k) full.push_back(pyb::slice(pyb::none(), pyb::none(), pyb::none()));
    } else {
      full.push_back(it);
    }
  }
  while (full.size() < ndim) full.push_back(pyb::slice(pyb::none(), pyb::none(), pyb::none()));
  const size_t first = channels > 1 ? 0 : 1;  // box axis of shape()[0]: c, or z without channels
  std::array<ssize_t, 4> lo{0, 0, 0, 0}, hi{1, 1, 1, 1};
  pyb::list rel;
  if (first == 1) rel.append(pyb::int_(0));
  const pyb::object py_slice = pyb::module_::import("builtins").attr("slice");
  for (size_t a = 0; a < ndim; ++a) {
    const ssize_t len = sh[a];
    const size_t b = a + first;
    const pyb::object& it = full[a];
    if (pyb::isinstance<pyb::slice>(it)) {
      ssize_t start = 0, stop = 0, step = 1, count = 0;
      if (!it.cast<pyb::slice>().compute(len, &start, &stop, &step, &count)) throw pyb::error_already_set();
      if (count == 0) {
        lo[b] = hi[b] = 0;
        rel.append(py_slice(0, 0, 1));
        continue;
      }
      const ssize_t last = start + (count - 1) * step;
      lo[b] = std::min(start, last), hi[b] = std::max(start, last) + 1;
      const ssize_t s0 = start - lo[b], s1 = last - lo[b] + (step > 0 ? 1 : -1);
      rel.append(py_slice(s0, s1 < 0 ? pyb::object(pyb::none()) : pyb::object(pyb::int_(s1)), step));
    } else if (pyb::isinstance<pyb::int_>(it) || pyb::hasattr(it, "__index__")) {
      ssize_t i = PyNumber_AsSsize_t(it.ptr(), PyExc_IndexError);
      if (i == -1 && PyErr_Occurred()) throw pyb::error_already_set();
      if (i < 0) i += len;
      if (i < 0 || i >= len)
        throw pyb::index_error("index " + std::string(pyb::str(it)) + " is out of bounds for axis " + std::to_string(a) +
                               " with size " + std::to_string(len));
      lo[b] = i, hi[b] = i + 1;
      rel.append(pyb::int_(0));
    } else {
      throw pyb::type_error("a Level is indexed by integers, slices and '...' (numpy's basic indexing); got " +
                            std::string(pyb::str(it.get_type().attr("__name__"))));
    }
  }
  pyb::array box = read_box(lo, hi);
  return box[pyb::tuple(rel)];
}

Volume open_volume(const std::string& path, const RawReadOptions& options) {
  Volume v;
  v.path = path;
  if (ScvReader::is_scv(path)) {
    if (options.dims || options.type || options.channel || options.timepoint || options.level)
      throw Error("'" + path + "' is a brick file: dims, dtype, channel, timepoint and level are for other formats "
                  "(its levels and channels are Volume.levels and the c axis)");
    auto reader = std::make_shared<const ScvReader>(path);
    v.reader = reader;
    v.format = "scv";
    const auto& h = reader->header();
    v.info.dims = h.dims, v.info.type = h.type, v.info.spacing = h.spacing, v.info.origin = h.origin;
    v.channels = reader->channel_count();
    for (uint32_t l = 0; l < reader->levels().size(); ++l)
      v.levels.push_back({reader, nullptr, l, reader->levels()[l].dims, h.type, v.channels});
  } else {
    auto source = std::make_shared<SourceVolume>(path, options);
    v.source = source;
    v.format = source->description();
    v.info = source->info();
    v.channels = source->channel_count();
    v.levels.push_back({nullptr, source, 0, v.info.dims, v.info.type, v.channels});
  }
  return v;
}

}  // namespace sparsecast::py
