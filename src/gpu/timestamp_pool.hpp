#pragma once
#include <vulkan/vulkan.h>

#include <cstdint>
#include <vector>

namespace sparsecast::gpu {
class Context;

// A query pool of GPU timestamps; durations between pairs are returned in milliseconds.
class TimestampPool {
 public:
  TimestampPool(const Context& context, uint32_t count);
  ~TimestampPool();
  TimestampPool(const TimestampPool&) = delete;
  TimestampPool& operator=(const TimestampPool&) = delete;

  void record_reset(VkCommandBuffer cmd) const;
  void record(VkCommandBuffer cmd, uint32_t index, VkPipelineStageFlagBits stage) const;
  // Waits for the results; returns (t[i+1] - t[i]) in ms for i = first, first + 2, ...
  std::vector<double> read_pair_durations_ms() const;

 private:
  VkDevice device_;
  VkQueryPool pool_ = VK_NULL_HANDLE;
  uint32_t count_;
  double period_ns_;
};

}  // namespace sparsecast::gpu
