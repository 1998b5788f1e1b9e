#pragma once
#include <vulkan/vulkan.h>

#include <atomic>
#include <functional>
#include <string>
#include <vector>

namespace sparsecast::gpu {

enum class DevicePreference { Auto, Lavapipe, Gpu };

// The process's memory mappings (lines of /proc/self/maps; 0 where there is none): what
// vm.max_map_count limits, and what lavapipe's sparse pages use up (Context::max_sparse_pages).
uint64_t process_memory_mappings();
// "auto", "lavapipe" (also "cpu"), "gpu"; throws Error otherwise.
DevicePreference parse_device_preference(const std::string& text);
const char* device_preference_name(DevicePreference preference);  // what parse_device_preference reads

struct ContextOptions {
  // Auto lets SPARSECAST_DEVICE decide, then prefers a real GPU over lavapipe.
  DevicePreference device = DevicePreference::Auto;
  // Validation layer: SPARSECAST_VALIDATION=1/0 decides; otherwise on in builds without NDEBUG.
  // Enabled only when the layer is installed (a note is printed when it is asked for but absent).
  bool quiet = false;  // do not print the "device:" line
  // Presentation (the viewer): instance extensions a window system needs (VK_KHR_surface and
  // its platform's), and VK_KHR_swapchain on the device, whose queue must then also draw
  // (graphics) besides computing. Empty: a headless context, as every command but `view` uses.
  std::vector<std::string> instance_extensions;
  bool swapchain = false;
};

// Instance, physical device, logical device, one queue and a command pool. Knows nothing of
// volumes. Sparse-binding features are enabled when the device has them (see has_sparse()).
class Context {
 public:
  explicit Context(const ContextOptions& options = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  VkInstance instance() const { return instance_; }
  VkDevice device() const { return device_; }
  VkPhysicalDevice physical_device() const { return physical_; }
  VkQueue queue() const { return queue_; }
  uint32_t queue_family() const { return queue_family_; }
  const VkPhysicalDeviceProperties& properties() const { return properties_; }
  std::string device_name() const { return properties_.deviceName; }
  bool is_cpu_device() const { return properties_.deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU; }
  bool has_sparse() const { return sparse_enabled_; }
  // Invocations per subgroup (Vulkan 1.1 core; lavapipe: its SIMD width, 8 at 256 bits).
  uint32_t subgroup_size() const { return subgroup_size_; }
  // How many sparse pages may be bound at once, all images together: lavapipe maps every bound
  // page into the process on its own (mmap), and an unbound page between bound ones splits the
  // reservation around it, so a resident set takes up to two memory mappings per page; the
  // kernel refuses mappings beyond vm.max_map_count (65530 by default), and lavapipe then
  // faults. So on a CPU device: half of what that limit leaves (less those in use and 4096 for
  // everything else), measured at the first call (before any page is bound; later calls return
  // the same, so a restarted stream does not count its predecessor's pages). Unlimited on a GPU.
  uint64_t max_sparse_pages() const;
  bool validation_enabled() const { return validation_enabled_; }
  // Validation messages of severity error seen so far (tests assert this stays 0).
  uint32_t validation_errors() const { return validation_errors_.load(); }
  double timestamp_period_ns() const { return properties_.limits.timestampPeriod; }

  // VK_KHR_push_descriptor (always enabled; the device is refused without it).
  PFN_vkCmdPushDescriptorSetKHR push_descriptor_set() const { return push_descriptor_set_; }
  uint32_t max_push_descriptors() const { return max_push_descriptors_; }

  // Index of a memory type allowed by `type_bits` with all of `required` flags; throws Error.
  uint32_t find_memory_type(uint32_t type_bits, VkMemoryPropertyFlags required) const;
  // Records commands with `record` into a one-time command buffer, submits and waits.
  void submit_and_wait(const std::function<void(VkCommandBuffer)>& record) const;

 private:
  void init(const ContextOptions& options);
  void release();
  static VKAPI_ATTR VkBool32 VKAPI_CALL debug_callback(
      VkDebugUtilsMessageSeverityFlagBitsEXT severity, VkDebugUtilsMessageTypeFlagsEXT types,
      const VkDebugUtilsMessengerCallbackDataEXT* data, void* user);

  VkInstance instance_ = VK_NULL_HANDLE;
  VkDebugUtilsMessengerEXT messenger_ = VK_NULL_HANDLE;
  VkPhysicalDevice physical_ = VK_NULL_HANDLE;
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  uint32_t queue_family_ = 0;
  VkCommandPool command_pool_ = VK_NULL_HANDLE;
  VkPhysicalDeviceProperties properties_{};
  VkPhysicalDeviceMemoryProperties memory_properties_{};
  PFN_vkCmdPushDescriptorSetKHR push_descriptor_set_ = nullptr;
  uint32_t max_push_descriptors_ = 0;
  uint32_t subgroup_size_ = 0;
  bool sparse_enabled_ = false;
  bool validation_enabled_ = false;
  mutable std::atomic<uint32_t> validation_errors_{0};
  mutable uint64_t max_sparse_pages_ = 0;  // 0: not measured yet
};

}  // namespace sparsecast::gpu
