#pragma once
// libFuzzer targets read files by path, as the product does: each input goes to a temp file.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "core/voxel_type.hpp"
#include "io/slab_source.hpp"

inline std::string fuzz_input_file(const uint8_t* data, size_t size, const char* suffix) {
  static const std::string path = "/tmp/sparsecast-fuzz-" + std::to_string(::getpid()) + suffix;
  FILE* f = std::fopen(path.c_str(), "wb");
  if (f) {
    std::fwrite(data, 1, size, f);
    std::fclose(f);
  }
  return path;
}

// Reads the first two slices of an opened Zarr source (and, with `last`, its last slice) where
// that is small: the reader keeps a row of chunks (chunk depth x the slice), so a fuzzed shape
// of huge slices or deep chunks is only opened, never read into gigabytes.
inline void fuzz_read_bounded_slices(sparsecast::SlabSource& source, bool last) {
  const auto& info = source.info();
  const size_t slice = size_t(info.dims[0]) * info.dims[1] * sparsecast::voxel_size(info.type);
  const auto md = source.metadata();
  uint64_t depth = 1;
  if (md.contains("chunk_shape") && md["chunk_shape"].size() >= 3) depth = md["chunk_shape"][md["chunk_shape"].size() - 3];
  if (slice >= (256u << 10) || depth * slice >= (16u << 20)) return;
  const uint32_t n = std::min<uint32_t>(2, info.dims[2]);
  std::vector<uint8_t> buffer(slice * n);
  source.read_slices(0, n, buffer.data());
  if (last && info.dims[2] > 2) source.read_slices(info.dims[2] - 1, 1, buffer.data());
}
