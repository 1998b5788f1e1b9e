#pragma once
// sparsecast.open's Volume and its levels: lazy array-likes over a .scv file's bricks (ScvReader,
// any level and channel, bricks decoded in parallel) or, for every other format the io room
// opens (open_slab_source), the volume read once on first access.
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "io/raw_volume.hpp"
#include "io/scv_reader.hpp"
#include "py_common.hpp"

namespace sparsecast::py {

// A volume of any format but .scv, read whole (every channel) the first time it is asked for.
class SourceVolume {
 public:
  SourceVolume(std::string path, RawReadOptions options);
  const VolumeInfo& info() const { return info_; }
  uint32_t channel_count() const { return uint32_t(display_.size()); }
  const std::vector<ChannelDisplay>& display() const { return display_; }
  const std::string& description() const { return description_; }
  // Channel c's voxels (x fastest), read on first use; thread-safe.
  const DenseVolume& channel(uint32_t c);

 private:
  std::string path_;
  RawReadOptions options_;
  VolumeInfo info_;
  std::vector<ChannelDisplay> display_;
  std::string description_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<DenseVolume>> channels_;
};

// One pyramid level: shape (z, y, x), or (c, z, y, x) for a volume of several channels.
struct Level {
  std::shared_ptr<const ScvReader> reader;  // a .scv file
  std::shared_ptr<SourceVolume> source;     // any other format (one level)
  uint32_t level = 0;
  Dims dims{};
  VoxelType type = VoxelType::UInt8;
  uint32_t channels = 1;

  std::vector<ssize_t> shape() const;
  // Voxels [c0, c1) x [z0, z1) x [y0, y1) x [x0, x1) as a C-order array (c, z, y, x).
  pyb::array read_box(const std::array<ssize_t, 4>& lo, const std::array<ssize_t, 4>& hi) const;
  pyb::object getitem(pyb::object key) const;
};

struct Volume {
  std::string path;
  std::string format;  // "scv", or the source's description
  std::shared_ptr<const ScvReader> reader;
  std::shared_ptr<SourceVolume> source;
  VolumeInfo info;
  uint32_t channels = 1;
  std::vector<Level> levels;
};

Volume open_volume(const std::string& path, const RawReadOptions& options);

}  // namespace sparsecast::py
