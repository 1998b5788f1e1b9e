#include "gpu/compute_pipeline.hpp"

#include "gpu/context.hpp"

#include <atomic>
#include <string>

#include "util/error.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {
namespace {
std::atomic<uint64_t> created_{0};
}  // namespace

ComputePipeline::ComputePipeline(const Context& context, std::span<const uint32_t> spirv,
                                 std::span<const VkDescriptorType> bindings,
                                 uint32_t push_constant_bytes,
                                 std::span<const SpecializationValue> specialization)
    : device_(context.device()),
      push_descriptor_set_(context.push_descriptor_set()),
      bindings_(bindings.begin(), bindings.end()),
      push_constant_bytes_(push_constant_bytes) {
  if (bindings_.size() > context.max_push_descriptors())
    throw Error("internal error: " + std::to_string(bindings_.size()) + " bindings, more than the device's " +
                std::to_string(context.max_push_descriptors()) + " push descriptors");
  try {
    std::vector<VkDescriptorSetLayoutBinding> layout_bindings;
    for (uint32_t i = 0; i < bindings_.size(); ++i)
      layout_bindings.push_back({i, bindings_[i], 1, VK_SHADER_STAGE_COMPUTE_BIT, nullptr});
    VkDescriptorSetLayoutCreateInfo set_info{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
    set_info.flags = VK_DESCRIPTOR_SET_LAYOUT_CREATE_PUSH_DESCRIPTOR_BIT_KHR;
    set_info.bindingCount = uint32_t(layout_bindings.size());
    set_info.pBindings = layout_bindings.data();
    check_vk(vkCreateDescriptorSetLayout(device_, &set_info, nullptr, &set_layout_),
             "vkCreateDescriptorSetLayout");

    VkPushConstantRange range{VK_SHADER_STAGE_COMPUTE_BIT, 0, push_constant_bytes_};
    VkPipelineLayoutCreateInfo layout_info{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
    layout_info.setLayoutCount = 1;
    layout_info.pSetLayouts = &set_layout_;
    layout_info.pushConstantRangeCount = push_constant_bytes_ ? 1 : 0;
    layout_info.pPushConstantRanges = &range;
    check_vk(vkCreatePipelineLayout(device_, &layout_info, nullptr, &layout_),
             "vkCreatePipelineLayout");

    VkShaderModuleCreateInfo module_info{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
    module_info.codeSize = spirv.size_bytes();
    module_info.pCode = spirv.data();
    check_vk(vkCreateShaderModule(device_, &module_info, nullptr, &module_), "vkCreateShaderModule");

    std::vector<VkSpecializationMapEntry> entries;
    std::vector<uint32_t> values;
    for (const auto& s : specialization) {
      entries.push_back({s.id, uint32_t(values.size() * 4), 4});
      values.push_back(s.value);
    }
    VkSpecializationInfo spec{uint32_t(entries.size()), entries.data(), values.size() * 4,
                              values.data()};
    VkComputePipelineCreateInfo info{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    info.stage.sType = VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO;
    info.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
    info.stage.module = module_;
    info.stage.pName = "main";
    info.stage.pSpecializationInfo = entries.empty() ? nullptr : &spec;
    info.layout = layout_;
    check_vk(vkCreateComputePipelines(device_, VK_NULL_HANDLE, 1, &info, nullptr, &pipeline_),
             "vkCreateComputePipelines");
    created_.fetch_add(1, std::memory_order_relaxed);
  } catch (...) {
    release();
    throw;
  }
}

ComputePipeline::~ComputePipeline() { release(); }

uint64_t ComputePipeline::created_count() { return created_.load(std::memory_order_relaxed); }

void ComputePipeline::release() {
  if (pipeline_) vkDestroyPipeline(device_, pipeline_, nullptr);
  if (module_) vkDestroyShaderModule(device_, module_, nullptr);
  if (layout_) vkDestroyPipelineLayout(device_, layout_, nullptr);
  if (set_layout_) vkDestroyDescriptorSetLayout(device_, set_layout_, nullptr);
  pipeline_ = VK_NULL_HANDLE;
  module_ = VK_NULL_HANDLE;
  layout_ = VK_NULL_HANDLE;
  set_layout_ = VK_NULL_HANDLE;
}

Bindings& Bindings::buffer(uint32_t binding, VkBuffer buffer, VkDeviceSize size) {
  Entry e{binding, VK_DESCRIPTOR_TYPE_MAX_ENUM};
  e.buffer = {buffer, 0, size};
  entries_.push_back(e);
  return *this;
}

Bindings& Bindings::sampled_image(uint32_t binding, VkImageView view, VkSampler sampler, VkImageLayout layout) {
  Entry e{binding, VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER};
  e.image = {sampler, view, layout};
  entries_.push_back(e);
  return *this;
}

Bindings& Bindings::storage_image(uint32_t binding, VkImageView view) {
  Entry e{binding, VK_DESCRIPTOR_TYPE_STORAGE_IMAGE};
  e.image = {VK_NULL_HANDLE, view, VK_IMAGE_LAYOUT_GENERAL};
  entries_.push_back(e);
  return *this;
}

void ComputePipeline::record(VkCommandBuffer cmd, const Bindings& bindings, const void* push_constants) const {
  // Every binding of the layout exactly once, of its type: a push descriptor left out is
  // undefined, not an error the driver reports.
  std::vector<uint8_t> given(bindings_.size(), 0);
  std::vector<VkWriteDescriptorSet> writes;
  writes.reserve(bindings.entries_.size());
  for (const Bindings::Entry& e : bindings.entries_) {
    if (e.binding >= bindings_.size() || given[e.binding]++)
      throw Error("internal error: binding " + std::to_string(e.binding) + " given twice or not in the layout");
    const VkDescriptorType type = bindings_[e.binding];
    const bool is_buffer = type == VK_DESCRIPTOR_TYPE_STORAGE_BUFFER || type == VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER;
    if (is_buffer != (e.type == VK_DESCRIPTOR_TYPE_MAX_ENUM) || (!is_buffer && e.type != type))
      throw Error("internal error: binding " + std::to_string(e.binding) + " given with the wrong descriptor type");
    VkWriteDescriptorSet w{VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    w.dstBinding = e.binding;
    w.descriptorCount = 1;
    w.descriptorType = type;
    if (is_buffer) w.pBufferInfo = &e.buffer;
    else w.pImageInfo = &e.image;
    writes.push_back(w);
  }
  if (writes.size() != bindings_.size())
    throw Error("internal error: " + std::to_string(bindings_.size() - writes.size()) + " of " +
                std::to_string(bindings_.size()) + " bindings not given");
  vkCmdBindPipeline(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, pipeline_);
  push_descriptor_set_(cmd, VK_PIPELINE_BIND_POINT_COMPUTE, layout_, 0, uint32_t(writes.size()), writes.data());
  if (push_constant_bytes_ && push_constants)
    vkCmdPushConstants(cmd, layout_, VK_SHADER_STAGE_COMPUTE_BIT, 0, push_constant_bytes_, push_constants);
}

}  // namespace sparsecast::gpu
