#include "gpu/spirv_reflect.hpp"

#include <unordered_map>

#include "util/error.hpp"

namespace sparsecast::gpu {
namespace {

// SPIR-V 1.x opcodes, decorations and storage classes (the specification's numbers).
constexpr uint32_t kOpTypeImage = 25, kOpTypeSampledImage = 27, kOpTypeArray = 28, kOpTypeRuntimeArray = 29,
                   kOpTypeStruct = 30, kOpTypePointer = 32, kOpVariable = 59, kOpDecorate = 71;
constexpr uint32_t kDecorationBlock = 2, kDecorationBufferBlock = 3, kDecorationBinding = 33, kDecorationSet = 34;
constexpr uint32_t kStorageUniform = 2, kStorageStorageBuffer = 12;

}  // namespace

std::map<uint32_t, VkDescriptorType> reflect_bindings(std::span<const uint32_t> words) {
  if (words.size() < 5 || words[0] != 0x07230203u) throw Error("reflect_bindings: not a SPIR-V module");
  std::unordered_map<uint32_t, uint32_t> binding, set, image_sampled, pointee, pointer_class, array_element;
  std::unordered_map<uint32_t, bool> sampled_image, buffer_block, structs;
  std::unordered_map<uint32_t, std::pair<uint32_t, uint32_t>> variables;  // id -> (pointer type, storage class)
  for (size_t i = 5; i < words.size();) {
    const uint32_t count = words[i] >> 16, op = words[i] & 0xffff;
    if (count == 0 || i + count > words.size()) throw Error("reflect_bindings: truncated instruction");
    const uint32_t* w = &words[i];
    if (op == kOpDecorate && count >= 3) {
      if (w[2] == kDecorationBinding && count >= 4) binding[w[1]] = w[3];
      if (w[2] == kDecorationSet && count >= 4) set[w[1]] = w[3];
      if (w[2] == kDecorationBufferBlock) buffer_block[w[1]] = true;
      if (w[2] == kDecorationBlock) structs[w[1]] = true;
    } else if (op == kOpTypeImage && count >= 8) {
      image_sampled[w[1]] = w[7];  // 1: sampled, 2: storage
    } else if (op == kOpTypeSampledImage) {
      sampled_image[w[1]] = true;
    } else if ((op == kOpTypeArray || op == kOpTypeRuntimeArray) && count >= 3) {
      array_element[w[1]] = w[2];
    } else if (op == kOpTypeStruct) {
      structs.try_emplace(w[1], false);
    } else if (op == kOpTypePointer && count >= 4) {
      pointer_class[w[1]] = w[2];
      pointee[w[1]] = w[3];
    } else if (op == kOpVariable && count >= 4) {
      variables[w[2]] = {w[1], w[3]};
    }
    i += count;
  }
  std::map<uint32_t, VkDescriptorType> out;
  for (const auto& [id, b] : binding) {
    const auto v = variables.find(id);
    if (v == variables.end() || (set.count(id) && set[id] != 0)) continue;
    uint32_t type = pointee[v->second.first];
    while (array_element.count(type)) type = array_element[type];
    VkDescriptorType kind;
    if (sampled_image.count(type)) kind = VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER;
    else if (image_sampled.count(type) && image_sampled[type] == 2) kind = VK_DESCRIPTOR_TYPE_STORAGE_IMAGE;
    else if (image_sampled.count(type)) kind = VK_DESCRIPTOR_TYPE_SAMPLED_IMAGE;
    else if (v->second.second == kStorageStorageBuffer || buffer_block.count(type)) kind = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    else if (v->second.second == kStorageUniform) kind = VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER;
    else throw Error("reflect_bindings: binding " + std::to_string(b) + " is of a kind not handled here");
    out[b] = kind;
  }
  return out;
}

}  // namespace sparsecast::gpu
