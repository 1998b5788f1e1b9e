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

// The resources of one dispatch, given when its commands are recorded (as Granite's
// set_texture): pipelines keep no descriptor sets, so a new volume, table, map or output image
// never rebuilds or rebinds a pipeline. Pushed with VK_KHR_push_descriptor by
// ComputePipeline::record, which checks that every binding of the layout is given once, with its
// type.
class Bindings {
 public:
  Bindings& buffer(uint32_t binding, VkBuffer buffer, VkDeviceSize size);
  Bindings& sampled_image(uint32_t binding, VkImageView view, VkSampler sampler,
                          VkImageLayout layout = VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL);
  Bindings& storage_image(uint32_t binding, VkImageView view);

 private:
  friend class ComputePipeline;
  struct Entry {
    uint32_t binding;
    VkDescriptorType type;  // VK_DESCRIPTOR_TYPE_MAX_ENUM for a buffer: the layout says which kind
    VkDescriptorBufferInfo buffer{};
    VkDescriptorImageInfo image{};
  };
  std::vector<Entry> entries_;
};

// A compute pipeline: one push-descriptor set layout, push constants and specialisation
// constants. Each variant of a shader (e.g. with and without sample counting) is its own
// ComputePipeline, so a timed variant never pays for what it does not use.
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

  // Binds the pipeline, pushes `bindings` (all of the layout's, each once; throws Error otherwise)
  // and the push constants.
  void record(VkCommandBuffer cmd, const Bindings& bindings, const void* push_constants) const;

  // Pipelines created in this process so far (tests: a new volume or table creates none).
  static uint64_t created_count();

 private:
  void release();
  VkDevice device_;
  PFN_vkCmdPushDescriptorSetKHR push_descriptor_set_;
  std::vector<VkDescriptorType> bindings_;
  uint32_t push_constant_bytes_;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  VkShaderModule module_ = VK_NULL_HANDLE;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
};

}  // namespace sparsecast::gpu
