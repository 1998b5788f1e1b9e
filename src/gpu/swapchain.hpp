#pragma once
#include <vulkan/vulkan.h>

#include <cstdint>
#include <optional>
#include <vector>

namespace sparsecast::gpu {
class Context;

// A swapchain on a window's surface with what one frame needs: a render pass whose colour
// attachment keeps what the frame copied into the image before it (load, not clear: the volume
// is blitted first, the panel drawn over it) and ends ready to present, framebuffers, and two
// frame slots (command buffer, fence, semaphores). Knows nothing of windows or volumes: the
// surface is created by whoever owns the window, and must outlive this object.
//
//   Swapchain chain(context, surface);   chain.resize(w, h);
//   if (auto f = chain.begin_frame()) { record into f->cmd ...; if (!chain.end_frame(*f)) chain.resize(w, h); }
class Swapchain {
 public:
  // Checks that the context's queue can present to the surface and picks an 8-bit UNORM format
  // (the ray caster's image holds display values: no sRGB encoding on top). Throws Error.
  Swapchain(const Context& context, VkSurfaceKHR surface);
  ~Swapchain();
  Swapchain(const Swapchain&) = delete;
  Swapchain& operator=(const Swapchain&) = delete;

  // (Re)creates the swapchain for a framebuffer of this size (the surface's current extent wins
  // where it has one); false when there is nothing to draw into (a minimised window: 0 x 0).
  bool resize(uint32_t width, uint32_t height);
  bool ready() const { return swapchain_ != VK_NULL_HANDLE; }
  VkExtent2D extent() const { return extent_; }
  VkFormat format() const { return format_.format; }
  VkRenderPass render_pass() const { return render_pass_; }
  uint32_t image_count() const { return uint32_t(images_.size()); }
  uint32_t min_image_count() const { return min_images_; }

  struct Frame {
    VkCommandBuffer cmd;      // begun; record the copy into `image` (in TRANSFER_DST_OPTIMAL), then the pass
    VkImage image;            // the swapchain image, in TRANSFER_DST_OPTIMAL once recording starts
    VkFramebuffer framebuffer;
    uint32_t index;
  };
  // Waits for the slot's previous frame, acquires an image and begins its command buffer (the
  // image already transitioned for the copy). nullopt: out of date (resize, then try again).
  // Throws Error when the surface or the device is lost (the display went away).
  std::optional<Frame> begin_frame();
  // Ends and submits the frame and presents it. false: the swapchain is out of date or
  // suboptimal (resize). Throws Error when the surface or device is lost.
  bool end_frame(const Frame& frame);
  // Waits until the queue has finished every frame (before resizing or destroying anything used).
  void wait_idle() const;

 private:
  void destroy_chain();
  const Context& context_;
  VkSurfaceKHR surface_;
  VkSurfaceFormatKHR format_{};
  VkSwapchainKHR swapchain_ = VK_NULL_HANDLE;
  VkRenderPass render_pass_ = VK_NULL_HANDLE;
  VkExtent2D extent_{};
  uint32_t min_images_ = 2;
  std::vector<VkImage> images_;
  std::vector<VkImageView> views_;
  std::vector<VkFramebuffer> framebuffers_;
  std::vector<VkSemaphore> rendered_;  // per swapchain image: its frame's commands are done
  struct Slot {
    VkCommandBuffer cmd = VK_NULL_HANDLE;
    VkFence done = VK_NULL_HANDLE;
    VkSemaphore acquired = VK_NULL_HANDLE;
  };
  static constexpr uint32_t kSlots = 2;
  Slot slots_[kSlots];
  uint32_t slot_ = 0;
  VkCommandPool pool_ = VK_NULL_HANDLE;
};

}  // namespace sparsecast::gpu
