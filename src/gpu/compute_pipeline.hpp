#pragma once
#include <vulkan/vulkan.h>

#include <cstdint>
#include <span>
#include <vector>

namespace sparsecast::gpu {
class Context;

struct SpecializationValue {
  uint32_t id;
  uint32_t value;  // bools are 0/1 (VkBool32), ints and floats as their 32 bits
};

// A compute pipeline with one descriptor set (allocated from its own pool), push constants and
// specialisation constants. Each variant of a shader (e.g. with and without sample counting) is
// its own ComputePipeline, so a timed variant never pays for what it does not use.
class ComputePipeline {
 public:
  ComputePipeline(const Context& context, std::span<const uint32_t> spirv,
                  std::span<const VkDescriptorType> bindings, uint32_t push_constant_bytes,
                  std::span<const SpecializationValue> specialization = {});
  ~ComputePipeline();
  ComputePipeline(const ComputePipeline&) = delete;
  ComputePipeline& operator=(const ComputePipeline&) = delete;

  VkPipeline handle() const { return pipeline_; }
  VkPipelineLayout layout() const { return layout_; }
  VkDescriptorSet descriptor_set() const { return set_; }

  void bind_buffer(uint32_t binding, VkBuffer buffer, VkDeviceSize size) const;
  void bind_sampled_image(uint32_t binding, VkImageView view, VkSampler sampler,
                          VkImageLayout layout = VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL) const;
  void bind_storage_image(uint32_t binding, VkImageView view) const;
  // Binds pipeline + set and pushes constants.
  void record_bind(VkCommandBuffer cmd, const void* push_constants) const;

 private:
  void release();
  VkDevice device_;
  std::vector<VkDescriptorType> bindings_;
  uint32_t push_constant_bytes_;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkDescriptorPool pool_ = VK_NULL_HANDLE;
  VkDescriptorSet set_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  VkShaderModule module_ = VK_NULL_HANDLE;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
};

}  // namespace sparsecast::gpu
