#pragma once
// Puts the ray caster's image on the window: the image goes through a staging buffer into an
// RGBA8 image, is blitted (scaled with linear filtering, when it was drawn at a reduced
// resolution) into the image area of the swapchain image (the window right of the docked panel),
// and the panel is drawn beside it.
#include <algorithm>
#include <memory>

#include "core/image.hpp"
#include "gpu/buffer.hpp"
#include "gpu/image.hpp"
#include "gpu/swapchain.hpp"
#include "view/imgui_layer.hpp"
#include "view/window.hpp"

namespace sparsecast::view {

class Presenter {
 public:
  Presenter(const gpu::Context& context, Window& window);
  ~Presenter();
  // Follows the window's framebuffer size; false while there is nothing to draw into (minimised).
  bool sync_size();
  // Whether the swapchain was re-created since the last call (the image shown is gone: draw again).
  bool resized() {
    const bool r = resized_;
    resized_ = false;
    return r;
  }
  unsigned width() const { return chain_->extent().width; }
  unsigned height() const { return chain_->extent().height; }
  // The image area: the window right of column x0 (the docked panel's width; 0 without a panel),
  // at least one pixel wide. Returns whether it changed (the image shown no longer fits: draw again).
  bool set_area(unsigned x0);
  unsigned area_x() const { return std::min(area_x_, width() > 0 ? width() - 1 : 0u); }
  unsigned area_width() const { return width() - area_x(); }
  // The image shown from now on (at most the window's size; drawn scaled to fill the area).
  void set_image(const ImageRGBA& image);
  ImGuiLayer& imgui() { return *imgui_; }
  // Presents the image with the widgets of the current ImGui frame over it (the frame is ended
  // either way). false: nothing was shown (out of date or minimised; sync_size() next).
  bool present();

 private:
  const gpu::Context& context_;
  Window& window_;
  std::unique_ptr<gpu::Swapchain> chain_;
  std::unique_ptr<ImGuiLayer> imgui_;
  std::unique_ptr<gpu::Image> frame_;      // RGBA8, the window's size
  std::unique_ptr<gpu::Buffer> staging_;
  unsigned image_w_ = 0, image_h_ = 0;     // the part of frame_ that holds the image
  unsigned upload_w_ = 0, upload_h_ = 0;   // what set_image staged: the image and its repeated edges
  unsigned area_x_ = 0;
  bool upload_ = false, out_of_date_ = true, resized_ = false;
};

}  // namespace sparsecast::view
