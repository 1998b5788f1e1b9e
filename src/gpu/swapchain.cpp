#include "gpu/swapchain.hpp"

#include <algorithm>
#include <string>

#include "util/error.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {
namespace {

// A lost surface or device is the display going away (an X server killed): one clear line.
[[noreturn]] void throw_lost(VkResult r, const char* what) {
  throw Error(std::string(what) + ": " +
              (r == VK_ERROR_SURFACE_LOST_KHR ? "the window's surface is lost (the display went away)"
               : r == VK_ERROR_DEVICE_LOST    ? "the Vulkan device is lost"
                                              : "failed (VkResult " + std::to_string(int(r)) + ")"));
}

}  // namespace

Swapchain::Swapchain(const Context& context, VkSurfaceKHR surface) : context_(context), surface_(surface) {
  VkBool32 supported = VK_FALSE;
  check_vk(vkGetPhysicalDeviceSurfaceSupportKHR(context.physical_device(), context.queue_family(), surface, &supported),
           "vkGetPhysicalDeviceSurfaceSupportKHR");
  if (!supported)
    throw Error("the Vulkan device '" + context.device_name() + "' cannot present to this window (use --device lavapipe)");
  uint32_t n = 0;
  check_vk(vkGetPhysicalDeviceSurfaceFormatsKHR(context.physical_device(), surface, &n, nullptr),
           "vkGetPhysicalDeviceSurfaceFormatsKHR");
  std::vector<VkSurfaceFormatKHR> formats(n);
  check_vk(vkGetPhysicalDeviceSurfaceFormatsKHR(context.physical_device(), surface, &n, formats.data()),
           "vkGetPhysicalDeviceSurfaceFormatsKHR");
  auto found = std::find_if(formats.begin(), formats.end(), [](const VkSurfaceFormatKHR& f) {
    return (f.format == VK_FORMAT_B8G8R8A8_UNORM || f.format == VK_FORMAT_R8G8B8A8_UNORM) &&
           f.colorSpace == VK_COLOR_SPACE_SRGB_NONLINEAR_KHR;
  });
  if (found == formats.end()) throw Error("the window offers no 8-bit UNORM swapchain format");
  format_ = *found;

  VkAttachmentDescription colour{};
  colour.format = format_.format;
  colour.samples = VK_SAMPLE_COUNT_1_BIT;
  colour.loadOp = VK_ATTACHMENT_LOAD_OP_LOAD;  // the volume was blitted in before the pass
  colour.storeOp = VK_ATTACHMENT_STORE_OP_STORE;
  colour.stencilLoadOp = VK_ATTACHMENT_LOAD_OP_DONT_CARE;
  colour.stencilStoreOp = VK_ATTACHMENT_STORE_OP_DONT_CARE;
  colour.initialLayout = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL;
  colour.finalLayout = VK_IMAGE_LAYOUT_PRESENT_SRC_KHR;
  VkAttachmentReference ref{0, VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL};
  VkSubpassDescription subpass{};
  subpass.pipelineBindPoint = VK_PIPELINE_BIND_POINT_GRAPHICS;
  subpass.colorAttachmentCount = 1;
  subpass.pColorAttachments = &ref;
  // The blit's writes before the pass loads and draws over them.
  VkSubpassDependency dependency{};
  dependency.srcSubpass = VK_SUBPASS_EXTERNAL;
  dependency.dstSubpass = 0;
  dependency.srcStageMask = VK_PIPELINE_STAGE_TRANSFER_BIT;
  dependency.dstStageMask = VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT;
  dependency.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
  dependency.dstAccessMask = VK_ACCESS_COLOR_ATTACHMENT_READ_BIT | VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT;
  VkRenderPassCreateInfo pass{VK_STRUCTURE_TYPE_RENDER_PASS_CREATE_INFO};
  pass.attachmentCount = 1;
  pass.pAttachments = &colour;
  pass.subpassCount = 1;
  pass.pSubpasses = &subpass;
  pass.dependencyCount = 1;
  pass.pDependencies = &dependency;
  check_vk(vkCreateRenderPass(context.device(), &pass, nullptr, &render_pass_), "vkCreateRenderPass");

  VkCommandPoolCreateInfo pool{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pool.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pool.queueFamilyIndex = context.queue_family();
  check_vk(vkCreateCommandPool(context.device(), &pool, nullptr, &pool_), "vkCreateCommandPool");
  for (Slot& s : slots_) {
    VkCommandBufferAllocateInfo alloc{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    alloc.commandPool = pool_;
    alloc.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    alloc.commandBufferCount = 1;
    check_vk(vkAllocateCommandBuffers(context.device(), &alloc, &s.cmd), "vkAllocateCommandBuffers");
    VkFenceCreateInfo fence{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    fence.flags = VK_FENCE_CREATE_SIGNALED_BIT;
    check_vk(vkCreateFence(context.device(), &fence, nullptr, &s.done), "vkCreateFence");
    VkSemaphoreCreateInfo sem{VK_STRUCTURE_TYPE_SEMAPHORE_CREATE_INFO};
    check_vk(vkCreateSemaphore(context.device(), &sem, nullptr, &s.acquired), "vkCreateSemaphore");
  }
}

Swapchain::~Swapchain() {
  VkDevice device = context_.device();
  vkDeviceWaitIdle(device);
  destroy_chain();
  if (swapchain_) vkDestroySwapchainKHR(device, swapchain_, nullptr);
  for (Slot& s : slots_) {
    if (s.done) vkDestroyFence(device, s.done, nullptr);
    if (s.acquired) vkDestroySemaphore(device, s.acquired, nullptr);
  }
  if (pool_) vkDestroyCommandPool(device, pool_, nullptr);
  if (render_pass_) vkDestroyRenderPass(device, render_pass_, nullptr);
}

void Swapchain::wait_idle() const {
  // Only our fences: the queue is shared with the ray caster, whose submits wait for themselves.
  // At most 5 s each: a frame that never completes (a lost device) must not hang the exit.
  for (const Slot& s : slots_) vkWaitForFences(context_.device(), 1, &s.done, VK_TRUE, 5'000'000'000ull);
}

void Swapchain::destroy_chain() {
  VkDevice device = context_.device();
  for (VkFramebuffer f : framebuffers_) vkDestroyFramebuffer(device, f, nullptr);
  for (VkImageView v : views_) vkDestroyImageView(device, v, nullptr);
  for (VkSemaphore s : rendered_) vkDestroySemaphore(device, s, nullptr);
  framebuffers_.clear();
  views_.clear();
  rendered_.clear();
  images_.clear();
}

bool Swapchain::resize(uint32_t width, uint32_t height) {
  VkDevice device = context_.device();
  // Presentation may still read the old images: the whole queue drains before they go.
  vkDeviceWaitIdle(device);
  VkSurfaceCapabilitiesKHR caps;
  const VkResult got = vkGetPhysicalDeviceSurfaceCapabilitiesKHR(context_.physical_device(), surface_, &caps);
  if (got != VK_SUCCESS) throw_lost(got, "vkGetPhysicalDeviceSurfaceCapabilitiesKHR");
  VkExtent2D extent = caps.currentExtent;
  if (extent.width == UINT32_MAX) {  // the surface takes the swapchain's size
    extent.width = std::clamp(width, caps.minImageExtent.width, caps.maxImageExtent.width);
    extent.height = std::clamp(height, caps.minImageExtent.height, caps.maxImageExtent.height);
  }
  destroy_chain();
  if (extent.width == 0 || extent.height == 0 || width == 0 || height == 0) {
    if (swapchain_) vkDestroySwapchainKHR(device, swapchain_, nullptr);
    swapchain_ = VK_NULL_HANDLE;
    extent_ = {0, 0};
    return false;
  }
  if (!(caps.supportedUsageFlags & VK_IMAGE_USAGE_TRANSFER_DST_BIT))
    throw Error("the window's swapchain images cannot be copied into (no TRANSFER_DST usage)");
  min_images_ = std::max<uint32_t>(2, caps.minImageCount);
  uint32_t count = std::max<uint32_t>(caps.minImageCount + 1, 2);
  if (caps.maxImageCount) count = std::min(count, caps.maxImageCount);
  VkSwapchainCreateInfoKHR info{VK_STRUCTURE_TYPE_SWAPCHAIN_CREATE_INFO_KHR};
  info.surface = surface_;
  info.minImageCount = count;
  info.imageFormat = format_.format;
  info.imageColorSpace = format_.colorSpace;
  info.imageExtent = extent;
  info.imageArrayLayers = 1;
  info.imageUsage = VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT;
  info.imageSharingMode = VK_SHARING_MODE_EXCLUSIVE;
  info.preTransform = caps.currentTransform;
  info.compositeAlpha = (caps.supportedCompositeAlpha & VK_COMPOSITE_ALPHA_OPAQUE_BIT_KHR)
                            ? VK_COMPOSITE_ALPHA_OPAQUE_BIT_KHR
                            : VkCompositeAlphaFlagBitsKHR(caps.supportedCompositeAlpha & -caps.supportedCompositeAlpha);
  info.presentMode = VK_PRESENT_MODE_FIFO_KHR;  // always available; frames are paced by the renderer anyway
  info.clipped = VK_TRUE;
  info.oldSwapchain = swapchain_;
  VkSwapchainKHR created = VK_NULL_HANDLE;
  const VkResult r = vkCreateSwapchainKHR(device, &info, nullptr, &created);
  if (swapchain_) vkDestroySwapchainKHR(device, swapchain_, nullptr);
  swapchain_ = VK_NULL_HANDLE;
  if (r != VK_SUCCESS) throw_lost(r, "vkCreateSwapchainKHR");
  swapchain_ = created;
  extent_ = extent;
  uint32_t n = 0;
  check_vk(vkGetSwapchainImagesKHR(device, swapchain_, &n, nullptr), "vkGetSwapchainImagesKHR");
  images_.resize(n);
  check_vk(vkGetSwapchainImagesKHR(device, swapchain_, &n, images_.data()), "vkGetSwapchainImagesKHR");
  for (VkImage image : images_) {
    views_.push_back(create_color_view(device, image, VK_IMAGE_VIEW_TYPE_2D, format_.format));
    VkFramebufferCreateInfo fb{VK_STRUCTURE_TYPE_FRAMEBUFFER_CREATE_INFO};
    fb.renderPass = render_pass_;
    fb.attachmentCount = 1;
    fb.pAttachments = &views_.back();
    fb.width = extent.width;
    fb.height = extent.height;
    fb.layers = 1;
    VkFramebuffer framebuffer = VK_NULL_HANDLE;
    check_vk(vkCreateFramebuffer(device, &fb, nullptr, &framebuffer), "vkCreateFramebuffer");
    framebuffers_.push_back(framebuffer);
    VkSemaphoreCreateInfo sem{VK_STRUCTURE_TYPE_SEMAPHORE_CREATE_INFO};
    VkSemaphore s = VK_NULL_HANDLE;
    check_vk(vkCreateSemaphore(device, &sem, nullptr, &s), "vkCreateSemaphore");
    rendered_.push_back(s);
  }
  return true;
}

std::optional<Swapchain::Frame> Swapchain::begin_frame() {
  if (!swapchain_) return std::nullopt;
  VkDevice device = context_.device();
  Slot& s = slots_[slot_];
  check_vk(vkWaitForFences(device, 1, &s.done, VK_TRUE, UINT64_MAX), "vkWaitForFences");
  uint32_t index = 0;
  // A finite time-out: an acquire that never returns (a display that stopped answering) becomes
  // an error instead of a hang.
  const VkResult r = vkAcquireNextImageKHR(device, swapchain_, 5'000'000'000ull, s.acquired, VK_NULL_HANDLE, &index);
  if (r == VK_ERROR_OUT_OF_DATE_KHR) return std::nullopt;
  if (r == VK_TIMEOUT || r == VK_NOT_READY) throw Error("the window's swapchain gave no image for 5 s (the display stopped answering)");
  if (r != VK_SUCCESS && r != VK_SUBOPTIMAL_KHR) throw_lost(r, "vkAcquireNextImageKHR");
  check_vk(vkResetCommandBuffer(s.cmd, 0), "vkResetCommandBuffer");
  VkCommandBufferBeginInfo begin{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  begin.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  check_vk(vkBeginCommandBuffer(s.cmd, &begin), "vkBeginCommandBuffer");
  VkImageMemoryBarrier barrier{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
  barrier.srcAccessMask = 0;
  barrier.dstAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
  barrier.oldLayout = VK_IMAGE_LAYOUT_UNDEFINED;  // the whole image is written by the copy
  barrier.newLayout = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL;
  barrier.srcQueueFamilyIndex = barrier.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
  barrier.image = images_[index];
  barrier.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
  // The acquire semaphore's wait is at the transfer stage (end_frame), so the barrier starts there.
  vkCmdPipelineBarrier(s.cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 0, nullptr, 0,
                       nullptr, 1, &barrier);
  return Frame{s.cmd, images_[index], framebuffers_[index], index};
}

bool Swapchain::end_frame(const Frame& frame) {
  Slot& s = slots_[slot_];
  slot_ = (slot_ + 1) % kSlots;
  check_vk(vkEndCommandBuffer(frame.cmd), "vkEndCommandBuffer");
  const VkPipelineStageFlags wait_stage = VK_PIPELINE_STAGE_TRANSFER_BIT;
  VkSubmitInfo submit{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  submit.waitSemaphoreCount = 1;
  submit.pWaitSemaphores = &s.acquired;
  submit.pWaitDstStageMask = &wait_stage;
  submit.commandBufferCount = 1;
  submit.pCommandBuffers = &frame.cmd;
  submit.signalSemaphoreCount = 1;
  submit.pSignalSemaphores = &rendered_[frame.index];
  // Reset only now: a frame abandoned before its submit (an error while recording) leaves the
  // fence signalled, so nothing waits on it forever afterwards.
  check_vk(vkResetFences(context_.device(), 1, &s.done), "vkResetFences");
  const VkResult submitted = vkQueueSubmit(context_.queue(), 1, &submit, s.done);
  if (submitted != VK_SUCCESS) throw_lost(submitted, "vkQueueSubmit");
  VkPresentInfoKHR present{VK_STRUCTURE_TYPE_PRESENT_INFO_KHR};
  present.waitSemaphoreCount = 1;
  present.pWaitSemaphores = &rendered_[frame.index];
  present.swapchainCount = 1;
  present.pSwapchains = &swapchain_;
  present.pImageIndices = &frame.index;
  const VkResult r = vkQueuePresentKHR(context_.queue(), &present);
  if (r == VK_ERROR_OUT_OF_DATE_KHR || r == VK_SUBOPTIMAL_KHR) return false;
  if (r != VK_SUCCESS) throw_lost(r, "vkQueuePresentKHR");
  return true;
}

}  // namespace sparsecast::gpu
