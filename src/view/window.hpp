#pragma once
// The viewer's window: GLFW on X11 (lavapipe presents to X windows, also under Xvfb), its Vulkan
// surface, and what the window system says happened (resizes, input), queued for the frame loop.
// A lost X connection (the server killed) ends the process with one line and exit status 1:
// Xlib cannot continue after it, and nothing is half written (outputs go through temporaries).
#include <vulkan/vulkan.h>

#include <string>
#include <vector>

struct GLFWwindow;

namespace sparsecast::view {

// The largest window: 3840x2160 pixels (4K UHD) in all, at most kMaxWindowSide on a side (and
// the device's maxImageDimension2D). The memory cap: a window costs about 80 bytes a pixel on
// lavapipe (the frame, its staging buffer, the swapchain images, the ray caster's image and
// read-back: 4096x4096 took 1.35 GB of RSS), so the cap holds the window to about 660 MB.
constexpr long kMaxWindowPixels = 3840L * 2160L;
constexpr int kMaxWindowSide = 8192;
// Throws Error "`what` WxH ..." when a window size is beyond the cap or `max_side`.
void check_window_size(long width, long height, const std::string& what, long max_side = kMaxWindowSide);

class Window {
 public:
  // Opens a resizable window; throws Error with a one-line reason (no display, no Vulkan WSI).
  Window(const std::string& title, int width, int height);
  ~Window();
  Window(const Window&) = delete;
  Window& operator=(const Window&) = delete;

  // Instance extensions the surface needs (VK_KHR_surface and VK_KHR_xcb/xlib_surface).
  static std::vector<std::string> required_instance_extensions();
  // Creates the surface on the instance (destroyed with the window, before the instance goes).
  VkSurfaceKHR create_surface(VkInstance instance);
  void destroy_surface();  // before the instance goes (the window may outlive the device)

  // Runs just before the process exits on a lost X connection (commit logs; nothing that talks to X).
  static void on_lost_display(void (*hook)());
  GLFWwindow* handle() const { return window_; }
  bool should_close() const;
  void request_close();
  void framebuffer_size(int& width, int& height) const;
  bool minimised() const;
  void set_size(int width, int height);
  void limit_size(int max_side);  // the window system refuses larger resizes (the user's included)
  void iconify(bool on);
  // Processes window-system events; waits up to `timeout_s` for one when positive.
  void poll(double timeout_s = 0) const;

 private:
  GLFWwindow* window_ = nullptr;
  VkInstance instance_ = VK_NULL_HANDLE;
  VkSurfaceKHR surface_ = VK_NULL_HANDLE;
};

}  // namespace sparsecast::view
