#include "gpu/timestamp_pool.hpp"

#include "gpu/context.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {

TimestampPool::TimestampPool(const Context& context, uint32_t count)
    : device_(context.device()), count_(count), period_ns_(context.timestamp_period_ns()) {
  VkQueryPoolCreateInfo info{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
  info.queryType = VK_QUERY_TYPE_TIMESTAMP;
  info.queryCount = count;
  check_vk(vkCreateQueryPool(device_, &info, nullptr, &pool_), "vkCreateQueryPool");
}

TimestampPool::~TimestampPool() {
  if (pool_) vkDestroyQueryPool(device_, pool_, nullptr);
}

void TimestampPool::record_reset(VkCommandBuffer cmd) const {
  vkCmdResetQueryPool(cmd, pool_, 0, count_);
}

void TimestampPool::record(VkCommandBuffer cmd, uint32_t index,
                           VkPipelineStageFlagBits stage) const {
  vkCmdWriteTimestamp(cmd, stage, pool_, index);
}

std::vector<double> TimestampPool::read_pair_durations_ms() const {
  std::vector<uint64_t> ticks(count_);
  check_vk(vkGetQueryPoolResults(device_, pool_, 0, count_, ticks.size() * sizeof(uint64_t),
                                 ticks.data(), sizeof(uint64_t),
                                 VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT),
           "vkGetQueryPoolResults");
  std::vector<double> ms;
  for (uint32_t i = 0; i + 1 < count_; i += 2)
    ms.push_back(double(ticks[i + 1] - ticks[i]) * period_ns_ * 1e-6);
  return ms;
}

}  // namespace sparsecast::gpu
