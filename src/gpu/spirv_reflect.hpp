#pragma once
// The descriptor bindings a SPIR-V module declares (set 0), read from its own decorations and
// types: what a hand-kept binding table is checked against (tests/test_shared_layout.cpp).
#include <vulkan/vulkan.h>

#include <cstdint>
#include <map>
#include <span>

namespace sparsecast::gpu {

// binding -> descriptor type, for every variable decorated with a Binding in descriptor set 0:
// storage images, combined image samplers, storage and uniform buffers. Throws Error on a module
// that is not SPIR-V or declares a resource of another kind.
std::map<uint32_t, VkDescriptorType> reflect_bindings(std::span<const uint32_t> spirv);

}  // namespace sparsecast::gpu
