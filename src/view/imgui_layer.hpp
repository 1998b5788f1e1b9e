#pragma once
// Dear ImGui (Debian's libimgui-dev 1.86, with its GLFW and Vulkan backends) drawn into the
// swapchain's render pass, over the volume.
#include <vulkan/vulkan.h>

struct GLFWwindow;

namespace sparsecast::gpu {
class Context;
class Swapchain;
}  // namespace sparsecast::gpu

namespace sparsecast::view {

class ImGuiLayer {
 public:
  // Installs ImGui's GLFW callbacks after the window's own (ImGui calls them first in turn).
  ImGuiLayer(const gpu::Context& context, GLFWwindow* window, const gpu::Swapchain& chain);
  ~ImGuiLayer();
  ImGuiLayer(const ImGuiLayer&) = delete;
  ImGuiLayer& operator=(const ImGuiLayer&) = delete;
  void new_frame();
  // Ends the frame's widgets and records their drawing (inside the swapchain's render pass).
  void record(VkCommandBuffer cmd);
  void swapchain_changed(const gpu::Swapchain& chain);
  // Whether ImGui wants the mouse or the keyboard (a panel under the cursor, a text field).
  bool wants_mouse() const;
  bool wants_keyboard() const;

 private:
  VkDevice device_;
  VkDescriptorPool pool_ = VK_NULL_HANDLE;
};

}  // namespace sparsecast::view
