#include "core/channel.hpp"

namespace sparsecast {

Vec3 default_channel_color(uint32_t index, uint32_t count) {
  if (count <= 1) return {1, 1, 1};
  if (count == 2) return index == 0 ? Vec3{1, 0, 1} : Vec3{0, 1, 0};
  static constexpr Vec3 kCycle[6] = {{0, 1, 1}, {1, 1, 0}, {1, 0, 1}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  return kCycle[index % 6];
}

std::string channel_label(const ChannelDisplay& channel, uint32_t index) {
  return channel.name.empty() ? "channel " + std::to_string(index) : channel.name;
}

}  // namespace sparsecast
