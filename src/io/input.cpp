#include "io/input.hpp"

#include <tbb/parallel_for.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <functional>

#include "core/checked.hpp"
#include "io/scv_reader.hpp"
#include "util/error.hpp"
#include "util/huge_pages.hpp"
#include "util/progress.hpp"

namespace sparsecast {
namespace {

// The slices read between two progress updates: about this many bytes (at least one slice).
constexpr uint64_t kSlabBytes = uint64_t(64) << 20;

}  // namespace

uint64_t default_dense_limit() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
  if (pages <= 0 || page <= 0) return uint64_t(4) << 30;  // unknown: 4 GiB
  return uint64_t(pages) * uint64_t(page) / 2;
}

std::string format_bytes(uint64_t bytes) {
  char text[32];
  if (bytes >= (uint64_t(1) << 30)) std::snprintf(text, sizeof text, "%.1f GiB", double(bytes) / double(1ull << 30));
  else if (bytes >= (uint64_t(1) << 20)) std::snprintf(text, sizeof text, "%.1f MiB", double(bytes) / double(1ull << 20));
  else std::snprintf(text, sizeof text, "%llu KiB", (unsigned long long)((bytes + 1023) >> 10));
  return text;
}

std::string convert_command(const std::string& path) {
  std::string name = path;
  while (name.size() > 1 && name.back() == '/') name.pop_back();
  // "brain.nii.gz" -> "brain", "cells.ome.zarr" -> "cells" (at least one character kept).
  for (bool stripped = true; stripped;) {
    stripped = false;
    for (const char* e : {".gz", ".nii", ".tif", ".tiff", ".btf", ".ome", ".nrrd", ".nhdr", ".raw", ".zarr", ".vdb"})
      if (name.size() > std::strlen(e) && name.compare(name.size() - std::strlen(e), std::string::npos, e) == 0 &&
          name[name.size() - std::strlen(e) - 1] != '/') {
        name.resize(name.size() - std::strlen(e));
        stripped = true;
      }
  }
  return "sparsecast convert " + path + " -o " + name + ".scv";
}

void require_brick_file(const std::string& path, const std::string& what) {
  if (ScvReader::is_scv(path)) return;
  const std::unique_ptr<SlabSource> source = open_slab_source(path, {});  // its own error if it is no volume
  throw Error(what + " needs a brick file (.scv), and '" + path + "' is not one (" + source->description() +
              "): convert it first (" + convert_command(path) + ")");
}

uint64_t check_dense_fits(const SlabSource& source, const std::string& path, uint64_t limit_bytes,
                          const std::string& limit_what) {
  const VolumeInfo& info = source.info();
  const uint32_t C = source.channel_count();
  // Checked: the sources check one channel's bytes against 2^62; C is at most kMaxChannels.
  const uint64_t one = checked::volume_bytes(info.dims, info.type, source.description());
  const uint64_t all = checked::mul(one, uint64_t(C), source.description() + ": every channel");
  if (all > limit_bytes) {
    throw Error("'" + path + "' holds " + format_bytes(all) + " of voxels (" + format_dims(info.dims) + " " +
                std::string(voxel_type_name(info.type)) + (C > 1 ? " x " + std::to_string(C) + " channels" : "") +
                "): more than " + limit_what + " (" + format_bytes(limit_bytes) +
                ") lets sparsecast read into memory; convert it to a brick file, which streams (" + convert_command(path) + ")");
  }
  return all;
}

DenseVolume read_whole(SlabSource& source, const std::function<void(uint64_t, uint64_t)>& progress) {
  DenseVolume v;
  v.info = source.info();
  const uint32_t W = v.info.dims[0], H = v.info.dims[1], D = v.info.dims[2];
  const size_t slice = size_t(W) * H * voxel_size(v.info.type);
  assign_huge(v.data, v.info.byte_size(), uint8_t(0));  // 2 MiB pages: the faults of a large volume cost 512x less
  if (v.data.empty()) return v;
  const uint32_t per_slab = uint32_t(std::clamp<uint64_t>(kSlabBytes / std::max<size_t>(slice, 1), 1, D));
  const bool rows = source.reads_rows();
  for (uint32_t z = 0; z < D; z += per_slab) {
    const uint32_t n = std::min(per_slab, D - z);
    if (rows) {
      // Whole slices, each on one thread: read_rows is safe from several threads at once.
      tbb::parallel_for(uint32_t(0), n, [&](uint32_t k) { source.read_rows(z + k, 1, 0, H, v.data.data() + slice * (z + k)); });
    } else {
      source.read_slices(z, n, v.data.data() + slice * z);
    }
    if (progress) progress(uint64_t(z + n) * slice, uint64_t(D) * slice);
  }
  return v;
}

DenseVolume read_raw_volume(const std::string& path, const RawReadOptions& options, size_t* replaced_non_finite) {
  DenseVolume volume = read_whole(*open_raw_source(path, options));
  const size_t replaced = replace_non_finite(volume);
  if (replaced_non_finite) *replaced_non_finite = replaced;
  return volume;
}

DenseInput load_dense_input(const std::string& path, const RawReadOptions& options, uint64_t limit_bytes,
                            const std::string& limit_what) {
  std::unique_ptr<SlabSource> source = open_slab_source(path, options);
  const uint32_t C = source->channel_count();
  const uint64_t total = check_dense_fits(*source, path, limit_bytes, limit_what);
  DenseInput in;
  in.display = source->channel_display();
  in.description = source->description();
  in.metadata = source->metadata();
  // Silent under a second (every small input); a long load shows convert's line.
  ProgressLine line("load", double(total), {.tenths = false, .delay_s = 1.0, .unit = "bytes"});
  uint64_t before = 0;
  for (uint32_t c = 0; c < C; ++c) {
    if (c > 0) {
      RawReadOptions o = options;
      o.channel = c;
      source = open_slab_source(path, o);
    }
    in.channels.push_back(read_whole(*source, [&](uint64_t done, uint64_t) { line.update(before + done, total); }));
    before += in.channels.back().data.size();
  }
  line.finish();
  return in;
}

}  // namespace sparsecast
