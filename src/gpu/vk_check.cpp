#include "gpu/vk_check.hpp"

#include "util/error.hpp"

namespace sparsecast::gpu {

const char* vk_result_name(VkResult result) {
  switch (result) {
#define SC_CASE(x) case x: return #x;
    SC_CASE(VK_SUCCESS) SC_CASE(VK_NOT_READY) SC_CASE(VK_TIMEOUT) SC_CASE(VK_INCOMPLETE)
    SC_CASE(VK_ERROR_OUT_OF_HOST_MEMORY) SC_CASE(VK_ERROR_OUT_OF_DEVICE_MEMORY)
    SC_CASE(VK_ERROR_INITIALIZATION_FAILED) SC_CASE(VK_ERROR_DEVICE_LOST)
    SC_CASE(VK_ERROR_MEMORY_MAP_FAILED) SC_CASE(VK_ERROR_LAYER_NOT_PRESENT)
    SC_CASE(VK_ERROR_EXTENSION_NOT_PRESENT) SC_CASE(VK_ERROR_FEATURE_NOT_PRESENT)
    SC_CASE(VK_ERROR_INCOMPATIBLE_DRIVER) SC_CASE(VK_ERROR_TOO_MANY_OBJECTS)
    SC_CASE(VK_ERROR_FORMAT_NOT_SUPPORTED) SC_CASE(VK_ERROR_FRAGMENTED_POOL)
    SC_CASE(VK_ERROR_OUT_OF_POOL_MEMORY)
#undef SC_CASE
    default: return "VK_ERROR_(unknown)";
  }
}

void check_vk(VkResult result, const char* what) {
  if (result != VK_SUCCESS)
    throw Error(std::string(what) + " failed: " + vk_result_name(result));
}

}  // namespace sparsecast::gpu
