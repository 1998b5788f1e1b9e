#pragma once
#include <vulkan/vulkan.h>

#include <atomic>
#include <functional>
#include <mutex>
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
  // The "device: NAME (lavapipe/CPU|GPU, Vulkan X.Y)" line on stderr that a context made without
  // `quiet` prints (one made quietly ahead of its use prints it when used: SceneRenderer).
  void print_device_line() const;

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
  bool is_lavapipe() const { return std::string(properties_.deviceName).find("llvmpipe") != std::string::npos; }
  // The threads a compute dispatch runs on: on lavapipe those of llvmpipe's compute thread pool
  // (LP_NUM_THREADS where set, else the CPUs this process may run on when more than one, at
  // most 32: llvmpipe_create_screen and LP_MAX_THREADS), each taking one contiguous run of the
  // workgroups (render/tile_cull.hpp, deal_tiles); 1 on any other device (it schedules its own).
  unsigned dispatch_threads() const;
  // The kernel's vm.max_map_count (65530 where /proc does not say; SPARSECAST_MAX_MAP_COUNT
  // overrides it, for tests): lavapipe maps every bound sparse page into the process on its own
  // (mmap), the kernel merges neighbouring mappings of neighbouring file offsets, refuses
  // mappings past this count, and lavapipe then faults on the failed mapping.
  uint64_t max_map_count() const;
  // How many sparse pages a resident set may hold, all images together, for a budget to be
  // planned with, on a CPU device (unlimited on a GPU): twice what the limit leaves (less the
  // mappings in use at the first call and kMappingMargin). On lavapipe SparseImage binds every
  // page at its own offset of one memory per image, so a resident set of r runs of neighbouring
  // pages takes 2r + 1 mappings whatever the order of its binds: planned as runs of 4 pages on
  // average (0.5 per page). The streamed sets are blobs of far longer runs (the pig-heart class
  // at 4 GiB: 0.16 mappings per page, docs/benchmarks.md "Lavapipe's mapping limit"). That is
  // an estimate: what keeps a bind from passing the limit is sparse_pages_allowed, which leaves
  // out what does not fit (and says so). Measured once (a restarted stream does not count its
  // predecessor's).
  uint64_t max_sparse_pages() const;
  // Of `pages` sparse binds or unbinds about to be made (each replaces one page of a mapping:
  // at most two mappings more, the one split and the new one), how many may be made without
  // passing max_map_count: all of them while an upper bound of the process's mappings (the last
  // count of /proc/self/maps plus two per page since) stays kMappingMargin below the limit, else
  // what a fresh count leaves. The margin is for what other threads map meanwhile (allocations,
  // code). Counts them as made. Thread-safe. `pages` on a GPU.
  uint64_t sparse_pages_allowed(uint64_t pages) const;
  static constexpr uint64_t kMappingMargin = 4096;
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
  mutable std::mutex mappings_mutex_;
  mutable uint64_t mappings_bound_ = 0;  // see sparse_pages_allowed; 0: not counted yet
};

}  // namespace sparsecast::gpu
