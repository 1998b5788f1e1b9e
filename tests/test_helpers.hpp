#pragma once
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>
#include <utility>

#include "maps/block_grid.hpp"
#include "core/synth.hpp"

namespace sparsecast::test_support {

// A fresh directory under the system temp dir, removed at the end of the test.
class TempDir {
 public:
  TempDir() {
    path_ = std::filesystem::temp_directory_path() /
            ("sparsecast-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter_++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  static inline int counter_ = 0;
};

// A file's bytes, and a file made of bytes (fixtures patched byte by byte).
inline std::vector<uint8_t> slurp_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}
inline void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
}

// A deterministic synthetic volume held in memory.
inline DenseVolume synth(SynthShape shape, Dims dims, VoxelType type, double occupancy = 0.1,
                         uint64_t seed = 1) {
  SynthOptions o;
  o.shape = shape;
  o.dims = dims;
  o.type = type;
  o.occupancy = occupancy;
  o.seed = seed;
  return synth_volume(o);
}

// The raw min and max over block (bx, by, bz) of `grid` and its one-voxel apron, by brute force
// (the definition that compute_block_ranges and the converter's summaries are checked against).
inline std::pair<double, double> block_apron_range(const DenseVolume& v, const BlockGrid& grid, uint32_t bx, uint32_t by,
                                                   uint32_t bz) {
  uint32_t x0, x1, y0, y1, z0, z1;
  grid.apron_range(0, bx, x0, x1);
  grid.apron_range(1, by, y0, y1);
  grid.apron_range(2, bz, z0, z1);
  double lo = 1e300, hi = -1e300;
  for (uint32_t z = z0; z <= z1; ++z)
    for (uint32_t y = y0; y <= y1; ++y)
      for (uint32_t x = x0; x <= x1; ++x) lo = std::min(lo, v.raw(x, y, z)), hi = std::max(hi, v.raw(x, y, z));
  return {lo, hi};
}

}  // namespace sparsecast::test_support
