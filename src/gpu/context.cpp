#include "gpu/context.hpp"

#include <algorithm>
#include <cstring>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>
#include <sched.h>
#include <unistd.h>

#include "util/error.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {
namespace {

constexpr const char* kValidationLayer = "VK_LAYER_KHRONOS_validation";
constexpr const char* kSetupHint = "run tools/setup.sh to install Mesa's lavapipe";

bool env_flag(const char* name, bool fallback) {
  const char* value = std::getenv(name);
  if (!value || !*value) return fallback;
  return !(std::strcmp(value, "0") == 0 || std::strcmp(value, "off") == 0 ||
           std::strcmp(value, "false") == 0);
}

bool layer_available(const char* name) {
  uint32_t count = 0;
  vkEnumerateInstanceLayerProperties(&count, nullptr);
  std::vector<VkLayerProperties> layers(count);
  vkEnumerateInstanceLayerProperties(&count, layers.data());
  for (const auto& l : layers)
    if (std::strcmp(l.layerName, name) == 0) return true;
  return false;
}

bool is_gpu_type(VkPhysicalDeviceType type) {
  return type == VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU ||
         type == VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU ||
         type == VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU;
}

int gpu_rank(VkPhysicalDeviceType type) {
  switch (type) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return 3;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return 2;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return 1;
    default: return 0;
  }
}

}  // namespace

DevicePreference parse_device_preference(const std::string& text) {
  if (text == "auto") return DevicePreference::Auto;
  if (text == "lavapipe" || text == "cpu") return DevicePreference::Lavapipe;
  if (text == "gpu") return DevicePreference::Gpu;
  throw Error("device must be auto, lavapipe or gpu (got '" + text + "')");
}

const char* device_preference_name(DevicePreference preference) {
  switch (preference) {
    case DevicePreference::Lavapipe: return "lavapipe";
    case DevicePreference::Gpu: return "gpu";
    default: return "auto";
  }
}

VKAPI_ATTR VkBool32 VKAPI_CALL Context::debug_callback(
    VkDebugUtilsMessageSeverityFlagBitsEXT severity, VkDebugUtilsMessageTypeFlagsEXT,
    const VkDebugUtilsMessengerCallbackDataEXT* data, void* user) {
  auto* self = static_cast<Context*>(user);
  if (severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT) {
    ++self->validation_errors_;
    std::fprintf(stderr, "vulkan validation error: %s\n", data->pMessage);
  } else if (severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT) {
    std::fprintf(stderr, "vulkan validation warning: %s\n", data->pMessage);
  }
  return VK_FALSE;
}

Context::Context(const ContextOptions& options) {
  // init() may throw after creating some handles; release() destroys whatever exists.
  try {
    init(options);
  } catch (...) {
    release();
    throw;
  }
}

void Context::init(const ContextOptions& options) {
#ifdef NDEBUG
  const bool want_validation = env_flag("SPARSECAST_VALIDATION", false);
#else
  const bool want_validation = env_flag("SPARSECAST_VALIDATION", true);
#endif
  validation_enabled_ = want_validation && layer_available(kValidationLayer);
  if (want_validation && !validation_enabled_ && !options.quiet)
    std::fprintf(stderr, "note: validation requested but %s is not installed\n", kValidationLayer);

  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "sparsecast";
  app.apiVersion = VK_API_VERSION_1_2;
  std::vector<const char*> layers, extensions;
  if (validation_enabled_) {
    layers.push_back(kValidationLayer);
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
  }
  for (const std::string& e : options.instance_extensions) extensions.push_back(e.c_str());
  VkDebugUtilsMessengerCreateInfoEXT messenger_info{
      VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
  messenger_info.messageSeverity = VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT |
                                   VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
  messenger_info.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT |
                               VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT |
                               VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT;
  messenger_info.pfnUserCallback = &Context::debug_callback;
  messenger_info.pUserData = this;

  VkInstanceCreateInfo instance_info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  instance_info.pApplicationInfo = &app;
  instance_info.enabledLayerCount = uint32_t(layers.size());
  instance_info.ppEnabledLayerNames = layers.data();
  instance_info.enabledExtensionCount = uint32_t(extensions.size());
  instance_info.ppEnabledExtensionNames = extensions.data();
  if (validation_enabled_) instance_info.pNext = &messenger_info;
  const VkResult created = vkCreateInstance(&instance_info, nullptr, &instance_);
  if (created == VK_ERROR_INCOMPATIBLE_DRIVER)
    throw Error(std::string("no Vulkan driver found (") + kSetupHint + ")");
  check_vk(created, "vkCreateInstance");
  if (validation_enabled_) {
    auto create = reinterpret_cast<PFN_vkCreateDebugUtilsMessengerEXT>(
        vkGetInstanceProcAddr(instance_, "vkCreateDebugUtilsMessengerEXT"));
    if (create) create(instance_, &messenger_info, nullptr, &messenger_);
  }

  // --- Pick the device. An explicit option wins over SPARSECAST_DEVICE, which wins over auto.
  DevicePreference preference = options.device;
  if (preference == DevicePreference::Auto) {
    if (const char* env = std::getenv("SPARSECAST_DEVICE"); env && *env)
      preference = parse_device_preference(env);
  }
  uint32_t count = 0;
  vkEnumeratePhysicalDevices(instance_, &count, nullptr);
  std::vector<VkPhysicalDevice> devices(count);
  vkEnumeratePhysicalDevices(instance_, &count, devices.data());
  if (devices.empty()) {
    throw Error(std::string("no Vulkan device found (") + kSetupHint + ")");
  }
  VkPhysicalDevice best_gpu = VK_NULL_HANDLE, cpu = VK_NULL_HANDLE;
  int best_rank = 0;
  for (VkPhysicalDevice d : devices) {
    VkPhysicalDeviceProperties p;
    vkGetPhysicalDeviceProperties(d, &p);
    if (p.deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU && !cpu) cpu = d;
    if (is_gpu_type(p.deviceType) && gpu_rank(p.deviceType) > best_rank) {
      best_rank = gpu_rank(p.deviceType);
      best_gpu = d;
    }
  }
  switch (preference) {
    case DevicePreference::Lavapipe: physical_ = cpu; break;
    case DevicePreference::Gpu: physical_ = best_gpu; break;
    case DevicePreference::Auto: physical_ = best_gpu ? best_gpu : cpu; break;
  }
  if (!physical_) {
    throw Error(preference == DevicePreference::Gpu
                    ? "no GPU Vulkan device found (use --device lavapipe for the CPU renderer)"
                    : std::string("no lavapipe (CPU) Vulkan device found (") + kSetupHint + ")");
  }
  vkGetPhysicalDeviceProperties(physical_, &properties_);
  vkGetPhysicalDeviceMemoryProperties(physical_, &memory_properties_);

  // --- One queue that can compute (and, where there is one, also bind sparse memory).
  uint32_t family_count = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(physical_, &family_count, nullptr);
  std::vector<VkQueueFamilyProperties> families(family_count);
  vkGetPhysicalDeviceQueueFamilyProperties(physical_, &family_count, families.data());
  int chosen = -1;
  for (uint32_t i = 0; i < family_count; ++i) {
    if (!(families[i].queueFlags & VK_QUEUE_COMPUTE_BIT)) continue;
    // The viewer draws its panel on the same queue (one queue: frames and uploads stay ordered).
    if (options.swapchain && !(families[i].queueFlags & VK_QUEUE_GRAPHICS_BIT)) continue;
    if (chosen < 0 || (families[i].queueFlags & VK_QUEUE_SPARSE_BINDING_BIT)) {
      const bool had_sparse =
          chosen >= 0 && (families[chosen].queueFlags & VK_QUEUE_SPARSE_BINDING_BIT);
      if (!had_sparse) chosen = int(i);
    }
  }
  if (chosen < 0) {
    throw Error(std::string("Vulkan device '") + properties_.deviceName +
                (options.swapchain ? "' has no queue that both computes and draws" : "' has no compute queue"));
  }
  queue_family_ = uint32_t(chosen);
  if (families[queue_family_].timestampValidBits == 0) {
    throw Error(std::string("Vulkan device '") + properties_.deviceName +
                "' has no timestamp queries on its compute queue");
  }

  VkPhysicalDeviceFeatures supported{};
  vkGetPhysicalDeviceFeatures(physical_, &supported);
  VkPhysicalDeviceFeatures enabled{};
  // The ray caster reads the volume with imageLoad from images declared without a format.
  if (!supported.shaderStorageImageReadWithoutFormat)
    throw Error(std::string("Vulkan device '") + properties_.deviceName +
                "' lacks shaderStorageImageReadWithoutFormat, which sparsecast reads volumes with");
  enabled.shaderStorageImageReadWithoutFormat = VK_TRUE;
  sparse_enabled_ = supported.sparseBinding && supported.sparseResidencyImage3D &&
                    supported.shaderResourceResidency &&
                    (families[queue_family_].queueFlags & VK_QUEUE_SPARSE_BINDING_BIT);
  if (sparse_enabled_) {
    enabled.sparseBinding = VK_TRUE;
    enabled.sparseResidencyImage3D = VK_TRUE;
    enabled.shaderResourceResidency = VK_TRUE;
  }
  // Push descriptors: pipelines hold no descriptor sets, resources are given when commands are
  // recorded (ComputePipeline::record), so a new volume or table never touches a pipeline.
  // Lavapipe and the desktop GPU drivers have it; core in Vulkan 1.4.
  uint32_t extension_count = 0;
  vkEnumerateDeviceExtensionProperties(physical_, nullptr, &extension_count, nullptr);
  std::vector<VkExtensionProperties> device_extensions(extension_count);
  vkEnumerateDeviceExtensionProperties(physical_, nullptr, &extension_count, device_extensions.data());
  const bool has_push = std::any_of(device_extensions.begin(), device_extensions.end(), [](const auto& e) {
    return std::strcmp(e.extensionName, VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME) == 0;
  });
  if (!has_push)
    throw Error(std::string("Vulkan device '") + properties_.deviceName + "' lacks " +
                VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME + ", which sparsecast binds its resources with");
  VkPhysicalDevicePushDescriptorPropertiesKHR push_properties{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PUSH_DESCRIPTOR_PROPERTIES_KHR};
  VkPhysicalDeviceSubgroupProperties subgroup_properties{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  push_properties.pNext = &subgroup_properties;
  VkPhysicalDeviceProperties2 properties2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  properties2.pNext = &push_properties;
  vkGetPhysicalDeviceProperties2(physical_, &properties2);
  max_push_descriptors_ = push_properties.maxPushDescriptors;
  subgroup_size_ = subgroup_properties.subgroupSize;
  std::vector<const char*> device_extension_names = {VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME};
  if (options.swapchain) {
    const bool has_swapchain = std::any_of(device_extensions.begin(), device_extensions.end(), [](const auto& e) {
      return std::strcmp(e.extensionName, VK_KHR_SWAPCHAIN_EXTENSION_NAME) == 0;
    });
    if (!has_swapchain)
      throw Error(std::string("Vulkan device '") + properties_.deviceName + "' cannot present to a window (no " +
                  VK_KHR_SWAPCHAIN_EXTENSION_NAME + ")");
    device_extension_names.push_back(VK_KHR_SWAPCHAIN_EXTENSION_NAME);
  }

  const float priority = 1.0f;
  VkDeviceQueueCreateInfo queue_info{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  queue_info.queueFamilyIndex = queue_family_;
  queue_info.queueCount = 1;
  queue_info.pQueuePriorities = &priority;
  VkDeviceCreateInfo device_info{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  device_info.queueCreateInfoCount = 1;
  device_info.pQueueCreateInfos = &queue_info;
  device_info.pEnabledFeatures = &enabled;
  device_info.enabledExtensionCount = uint32_t(device_extension_names.size());
  device_info.ppEnabledExtensionNames = device_extension_names.data();
  const VkResult device_created = vkCreateDevice(physical_, &device_info, nullptr, &device_);
  check_vk(device_created, "vkCreateDevice");
  vkGetDeviceQueue(device_, queue_family_, 0, &queue_);
  push_descriptor_set_ = reinterpret_cast<PFN_vkCmdPushDescriptorSetKHR>(
      vkGetDeviceProcAddr(device_, "vkCmdPushDescriptorSetKHR"));
  if (!push_descriptor_set_) throw Error("vkCmdPushDescriptorSetKHR is missing although the extension is enabled");

  VkCommandPoolCreateInfo pool_info{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pool_info.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pool_info.queueFamilyIndex = queue_family_;
  check_vk(vkCreateCommandPool(device_, &pool_info, nullptr, &command_pool_), "vkCreateCommandPool");

  if (!options.quiet) print_device_line();
}

void Context::print_device_line() const {
  std::fprintf(stderr, "device: %s (%s, Vulkan %u.%u%s)\n", properties_.deviceName,
               is_cpu_device() ? "lavapipe/CPU" : "GPU",
               VK_API_VERSION_MAJOR(properties_.apiVersion),
               VK_API_VERSION_MINOR(properties_.apiVersion),
               validation_enabled_ ? ", validation on" : "");
}

uint64_t process_memory_mappings() {
  uint64_t n = 0;
  if (std::FILE* f = std::fopen("/proc/self/maps", "r")) {
    for (int c; (c = std::fgetc(f)) != EOF;) n += c == '\n';
    std::fclose(f);
  }
  return n;
}

uint64_t Context::max_map_count() const {
  uint64_t limit = 65530;  // the kernel's default, where /proc does not say
  if (std::FILE* f = std::fopen("/proc/sys/vm/max_map_count", "r")) {
    unsigned long long v = 0;
    if (std::fscanf(f, "%llu", &v) == 1 && v > 0) limit = v;
    std::fclose(f);
  }
  if (const char* e = std::getenv("SPARSECAST_MAX_MAP_COUNT")) {
    const unsigned long long v = std::strtoull(e, nullptr, 10);
    if (v > 0) limit = v;
  }
  return limit;
}

unsigned Context::dispatch_threads() const {
  if (!is_lavapipe()) return 1;
  long threads = 0;
  if (const char* e = std::getenv("LP_NUM_THREADS")) {
    threads = std::strtol(e, nullptr, 0);
  } else {
    cpu_set_t set;
    CPU_ZERO(&set);
    const long cpus = sched_getaffinity(0, sizeof(set), &set) == 0 ? CPU_COUNT(&set) : sysconf(_SC_NPROCESSORS_ONLN);
    threads = cpus > 1 ? cpus : 0;
  }
  // 0 threads: llvmpipe runs the workgroups on the submitting thread, in order (one run).
  return unsigned(std::clamp(threads, 1L, 32L));
}

uint64_t Context::max_sparse_pages() const {
  if (!is_cpu_device()) return UINT64_MAX;
  if (max_sparse_pages_) return max_sparse_pages_;
  const uint64_t limit = max_map_count(), reserve = process_memory_mappings() + kMappingMargin;
  max_sparse_pages_ = limit > reserve ? 2 * (limit - reserve) : 1;
  return max_sparse_pages_;
}

uint64_t Context::sparse_pages_allowed(uint64_t pages) const {
  if (!is_cpu_device() || pages == 0) return pages;
  std::lock_guard<std::mutex> lock(mappings_mutex_);
  const uint64_t limit = max_map_count();
  auto room = [&] { return limit > mappings_bound_ + kMappingMargin ? (limit - mappings_bound_ - kMappingMargin) / 2 : 0; };
  if (mappings_bound_ == 0 || room() < pages) mappings_bound_ = process_memory_mappings();
  const uint64_t n = std::min(pages, room());
  mappings_bound_ += 2 * n;
  return n;
}

Context::~Context() { release(); }

void Context::release() {
  if (device_) {
    vkDeviceWaitIdle(device_);
    if (command_pool_) vkDestroyCommandPool(device_, command_pool_, nullptr);
    vkDestroyDevice(device_, nullptr);
    device_ = VK_NULL_HANDLE;
  }
  if (instance_) {
    if (messenger_) {
      auto destroy = reinterpret_cast<PFN_vkDestroyDebugUtilsMessengerEXT>(
          vkGetInstanceProcAddr(instance_, "vkDestroyDebugUtilsMessengerEXT"));
      if (destroy) destroy(instance_, messenger_, nullptr);
      messenger_ = VK_NULL_HANDLE;
    }
    vkDestroyInstance(instance_, nullptr);
    instance_ = VK_NULL_HANDLE;
  }
}

uint32_t Context::find_memory_type(uint32_t type_bits, VkMemoryPropertyFlags required) const {
  for (uint32_t i = 0; i < memory_properties_.memoryTypeCount; ++i)
    if ((type_bits & (1u << i)) &&
        (memory_properties_.memoryTypes[i].propertyFlags & required) == required)
      return i;
  throw Error("no Vulkan memory type with the required properties");
}

void Context::submit_and_wait(const std::function<void(VkCommandBuffer)>& record) const {
  VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  alloc.commandPool = command_pool_;
  alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  alloc.commandBufferCount = 1;
  VkCommandBuffer cmd;
  check_vk(vkAllocateCommandBuffers(device_, &alloc, &cmd), "vkAllocateCommandBuffers");
  struct Free {
    VkDevice d; VkCommandPool p; VkCommandBuffer c; VkFence f = VK_NULL_HANDLE;
    ~Free() {
      if (f) vkDestroyFence(d, f, nullptr);
      vkFreeCommandBuffers(d, p, 1, &c);
    }
  } guard{device_, command_pool_, cmd};
  VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  check_vk(vkBeginCommandBuffer(cmd, &begin), "vkBeginCommandBuffer");
  record(cmd);
  check_vk(vkEndCommandBuffer(cmd), "vkEndCommandBuffer");
  VkFenceCreateInfo fence_info{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  check_vk(vkCreateFence(device_, &fence_info, nullptr, &guard.f), "vkCreateFence");
  VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  submit.commandBufferCount = 1;
  submit.pCommandBuffers = &cmd;
  check_vk(vkQueueSubmit(queue_, 1, &submit, guard.f), "vkQueueSubmit");
  check_vk(vkWaitForFences(device_, 1, &guard.f, VK_TRUE, UINT64_MAX), "vkWaitForFences");
}

}  // namespace sparsecast::gpu
