#pragma once
#include <vulkan/vulkan.h>

#include <cstddef>

namespace sparsecast::gpu {
class Context;

// A VkBuffer with its own memory. Host-visible buffers stay mapped for their lifetime.
class Buffer {
 public:
  Buffer(const Context& context, VkDeviceSize size, VkBufferUsageFlags usage, bool host_visible);
  ~Buffer();
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;

  VkBuffer handle() const { return buffer_; }
  VkDeviceSize size() const { return size_; }
  void* mapped() const { return mapped_; }  // nullptr unless host visible

 private:
  void release();
  VkDevice device_;
  VkBuffer buffer_ = VK_NULL_HANDLE;
  VkDeviceMemory memory_ = VK_NULL_HANDLE;
  VkDeviceSize size_;
  void* mapped_ = nullptr;
};

}  // namespace sparsecast::gpu
