#pragma once
#include <unistd.h>

#include <filesystem>
#include <string>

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

}  // namespace sparsecast::test_support
