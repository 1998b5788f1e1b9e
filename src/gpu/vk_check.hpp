#pragma once
#include <vulkan/vulkan.h>

#include <string>

namespace sparsecast::gpu {

const char* vk_result_name(VkResult result);
// Throws Error("WHAT failed: VK_ERROR_...") unless result is VK_SUCCESS.
void check_vk(VkResult result, const char* what);

}  // namespace sparsecast::gpu
