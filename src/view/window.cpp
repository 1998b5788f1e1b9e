#include "view/window.hpp"

#define GLFW_INCLUDE_VULKAN
#include <GLFW/glfw3.h>
#include <X11/Xlib.h>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "util/error.hpp"

namespace sparsecast::view {
namespace {

// Xlib calls this when the connection to the X server breaks (the server was killed); returning
// from it makes Xlib exit the process anyway, so the viewer says why and exits here, without
// touching anything that still talks to X (tearing down a window on a dead connection calls back
// here). Status 1: the session ended by an error, not by the user.
void (*g_lost_display_hook)() = nullptr;

int on_x_io_error(Display*) {
  if (g_lost_display_hook) g_lost_display_hook();
  std::fprintf(stderr, "sparsecast: error: lost the connection to the X display (the X server went away)\n");
  std::fflush(stderr);
  std::_Exit(1);
}

std::string glfw_error() {
  const char* text = nullptr;
  const int code = glfwGetError(&text);
  return code == GLFW_NO_ERROR ? "unknown reason" : (text ? text : "GLFW error " + std::to_string(code));
}

}  // namespace

void check_window_size(long width, long height, const std::string& what, long max_side) {
  const long side = std::min<long>(max_side, kMaxWindowSide);
  if (width < 1 || height < 1 || width > side || height > side || width * height > kMaxWindowPixels)
    throw Error(what + " " + std::to_string(width) + "x" + std::to_string(height) + " is beyond the viewer's window cap (" +
                std::to_string(kMaxWindowPixels) + " pixels, 3840x2160, and at most " + std::to_string(side) +
                " on a side)");
}

void Window::on_lost_display(void (*hook)()) { g_lost_display_hook = hook; }

Window::Window(const std::string& title, int width, int height) {
  XSetIOErrorHandler(&on_x_io_error);
  // A write to a dead X server must fail with EPIPE (which ends in on_x_io_error's one line), not
  // kill the process by SIGPIPE: which of the two a killed server causes depended on whether the
  // next call read or wrote.
  std::signal(SIGPIPE, SIG_IGN);
  glfwInitHint(GLFW_JOYSTICK_HAT_BUTTONS, GLFW_FALSE);
  if (!glfwInit()) {
    const char* display = std::getenv("DISPLAY");
    throw Error("cannot open a window: " + glfw_error() +
                (display && *display ? "" : " (DISPLAY is not set: on a machine without a display run `xvfb-run -s \"-screen 0 1280x1024x24\" sparsecast view ...`)"));
  }
  if (!glfwVulkanSupported()) {
    glfwTerminate();
    throw Error("cannot open a window: this display offers no Vulkan surface (no VK_KHR_xcb_surface)");
  }
  glfwWindowHint(GLFW_CLIENT_API, GLFW_NO_API);
  glfwWindowHint(GLFW_RESIZABLE, GLFW_TRUE);
  window_ = glfwCreateWindow(width, height, title.c_str(), nullptr, nullptr);
  if (!window_) {
    const std::string why = glfw_error();
    glfwTerminate();
    throw Error("cannot open a window: " + why);
  }
}

void Window::destroy_surface() {
  if (surface_) vkDestroySurfaceKHR(instance_, surface_, nullptr);
  surface_ = VK_NULL_HANDLE;
}

Window::~Window() {
  destroy_surface();
  if (window_) glfwDestroyWindow(window_);
  glfwTerminate();
}

std::vector<std::string> Window::required_instance_extensions() {
  uint32_t n = 0;
  const char** names = glfwGetRequiredInstanceExtensions(&n);
  if (!names) throw Error("cannot open a window: " + glfw_error());
  return std::vector<std::string>(names, names + n);
}

VkSurfaceKHR Window::create_surface(VkInstance instance) {
  instance_ = instance;
  const VkResult r = glfwCreateWindowSurface(instance, window_, nullptr, &surface_);
  if (r != VK_SUCCESS) throw Error("cannot create a Vulkan surface for the window (VkResult " + std::to_string(int(r)) + ")");
  return surface_;
}

bool Window::should_close() const { return glfwWindowShouldClose(window_); }
void Window::request_close() { glfwSetWindowShouldClose(window_, GLFW_TRUE); }
void Window::framebuffer_size(int& width, int& height) const { glfwGetFramebufferSize(window_, &width, &height); }
bool Window::minimised() const { return glfwGetWindowAttrib(window_, GLFW_ICONIFIED); }
void Window::set_size(int width, int height) { glfwSetWindowSize(window_, width, height); }
void Window::limit_size(int max_side) {
  glfwSetWindowSizeLimits(window_, 1, 1, std::min(max_side, kMaxWindowSide), std::min(max_side, kMaxWindowSide));
}
void Window::iconify(bool on) {
  if (on) glfwIconifyWindow(window_);
  else glfwRestoreWindow(window_);
}
void Window::poll(double timeout_s) const {
  if (timeout_s > 0) glfwWaitEventsTimeout(timeout_s);
  else glfwPollEvents();
}

}  // namespace sparsecast::view
