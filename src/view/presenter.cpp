#include "view/presenter.hpp"

#include <imgui.h>

#include <algorithm>

#include "util/error.hpp"
#include "gpu/context.hpp"

namespace sparsecast::view {

Presenter::Presenter(const gpu::Context& context, Window& window) : context_(context), window_(window) {
  chain_ = std::make_unique<gpu::Swapchain>(context, window.create_surface(context.instance()));
  VkFormatProperties props;
  vkGetPhysicalDeviceFormatProperties(context.physical_device(), VK_FORMAT_R8G8B8A8_UNORM, &props);
  if (!(props.optimalTilingFeatures & VK_FORMAT_FEATURE_BLIT_SRC_BIT) ||
      !(props.optimalTilingFeatures & VK_FORMAT_FEATURE_SAMPLED_IMAGE_FILTER_LINEAR_BIT))
    throw Error("the Vulkan device cannot blit RGBA8 images with linear filtering (the viewer scales frames so)");
  vkGetPhysicalDeviceFormatProperties(context.physical_device(), chain_->format(), &props);
  if (!(props.optimalTilingFeatures & VK_FORMAT_FEATURE_BLIT_DST_BIT))
    throw Error("the Vulkan device cannot blit into the window's swapchain format");
  sync_size();
  imgui_ = std::make_unique<ImGuiLayer>(context, window.handle(), *chain_);
}

Presenter::~Presenter() {
  chain_->wait_idle();
  imgui_.reset();
  frame_.reset();
  staging_.reset();
  chain_.reset();
  window_.destroy_surface();
}

bool Presenter::sync_size() {
  int w = 0, h = 0;
  window_.framebuffer_size(w, h);
  const VkExtent2D e = chain_->extent();
  if (w <= 0 || h <= 0 || window_.minimised()) return false;
  if (!out_of_date_ && chain_->ready() && e.width == unsigned(w) && e.height == unsigned(h)) return true;
  chain_->wait_idle();
  if (!chain_->resize(unsigned(w), unsigned(h))) return false;
  out_of_date_ = false;
  resized_ = true;
  if (imgui_) imgui_->swapchain_changed(*chain_);
  const VkExtent2D n = chain_->extent();
  if (!frame_ || frame_->extent().width != n.width || frame_->extent().height != n.height) {
    frame_ = std::make_unique<gpu::Image>(context_, VK_IMAGE_TYPE_2D, VK_FORMAT_R8G8B8A8_UNORM,
                                          VkExtent3D{n.width, n.height, 1},
                                          VK_IMAGE_USAGE_TRANSFER_DST_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT |
                                              VK_IMAGE_USAGE_SAMPLED_BIT);  // sampled: gpu::Image makes a view
    staging_ = std::make_unique<gpu::Buffer>(context_, VkDeviceSize(n.width) * n.height * 4,
                                             VK_BUFFER_USAGE_TRANSFER_SRC_BIT, true);
    context_.submit_and_wait([&](VkCommandBuffer cmd) {
      frame_->transition(cmd, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    });
    image_w_ = image_h_ = 0;  // nothing to show until the next image
  }
  return true;
}

bool Presenter::set_area(unsigned x0) {
  const unsigned before = area_x();
  area_x_ = x0;
  return area_x() != before;
}

void Presenter::set_image(const ImageRGBA& image) {
  if (!frame_) return;
  chain_->wait_idle();  // the frames in flight may still copy from the staging buffer
  image_w_ = std::min(image.width, frame_->extent().width);
  image_h_ = std::min(image.height, frame_->extent().height);
  // One column and one row past the image repeat its last ones (where frame_ has room): the
  // enlarging linear blit reads the texels just past its source region (vkCmdBlitImage clamps to
  // the edge of the whole image, not of the region), and those must not be what an earlier,
  // larger frame left there (a faint line of it along the area's bottom and right edges).
  const bool empty = image_w_ == 0 || image_h_ == 0;
  upload_w_ = empty ? 0 : std::min(image_w_ + 1, frame_->extent().width);
  upload_h_ = empty ? 0 : std::min(image_h_ + 1, frame_->extent().height);
  uint8_t* out = static_cast<uint8_t*>(staging_->mapped());
  for (unsigned y = 0; y < upload_h_; ++y)
    for (unsigned x = 0; x < upload_w_; ++x) {
      const float* p = image.at(std::min(x, image_w_ - 1), std::min(y, image_h_ - 1));
      uint8_t* o = out + (size_t(y) * upload_w_ + x) * 4;
      // The colour over black, as write_png stores it: the screen shows what a screenshot holds.
      o[0] = quantize_channel(p[0]), o[1] = quantize_channel(p[1]), o[2] = quantize_channel(p[2]), o[3] = 255;
    }
  upload_ = true;
}

bool Presenter::present() {
  const auto frame = out_of_date_ ? std::nullopt : chain_->begin_frame();
  if (!frame) {
    ImGui::EndFrame();
    out_of_date_ = true;
    return false;
  }
  VkCommandBuffer cmd = frame->cmd;
  if (upload_ && image_w_ && image_h_) {
    frame_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL);
    VkBufferImageCopy copy{};
    copy.bufferRowLength = upload_w_;
    copy.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    copy.imageExtent = {upload_w_, upload_h_, 1};
    vkCmdCopyBufferToImage(cmd, staging_->handle(), frame_->handle(), VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &copy);
    frame_->transition(cmd, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL);
    upload_ = false;
  }
  const VkExtent2D e = chain_->extent();
  const unsigned x0 = area_x();
  if (!(image_w_ && image_h_) || x0 > 0) {  // black where no image goes (under the panel)
    VkClearColorValue black{};
    VkImageSubresourceRange range{VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
    vkCmdClearColorImage(cmd, frame->image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, &black, 1, &range);
  }
  if (image_w_ && image_h_) {
    if (x0 > 0) {  // the clear before the blit into the same image
      VkImageMemoryBarrier b{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
      b.srcAccessMask = b.dstAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
      b.oldLayout = b.newLayout = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL;
      b.srcQueueFamilyIndex = b.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
      b.image = frame->image;
      b.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
      vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 0, nullptr, 0,
                           nullptr, 1, &b);
    }
    VkImageBlit blit{};
    blit.srcSubresource = blit.dstSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    blit.srcOffsets[1] = {int32_t(image_w_), int32_t(image_h_), 1};
    blit.dstOffsets[0] = {int32_t(x0), 0, 0};
    blit.dstOffsets[1] = {int32_t(e.width), int32_t(e.height), 1};
    // Nearest at full size: the window shows the frame's bytes, unfiltered. Enlarged (a frame drawn
    // at a reduced resolution while moving): linear, so that it is smooth and not a mosaic of
    // repeated pixels (the constructor checked that RGBA8 filters linearly).
    const bool scaled = image_w_ != e.width - x0 || image_h_ != e.height;
    vkCmdBlitImage(cmd, frame_->handle(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, frame->image,
                   VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &blit, scaled ? VK_FILTER_LINEAR : VK_FILTER_NEAREST);
  }
  VkRenderPassBeginInfo pass{VK_STRUCTURE_TYPE_RENDER_PASS_BEGIN_INFO};
  pass.renderPass = chain_->render_pass();
  pass.framebuffer = frame->framebuffer;
  pass.renderArea = {{0, 0}, e};
  vkCmdBeginRenderPass(cmd, &pass, VK_SUBPASS_CONTENTS_INLINE);
  imgui_->record(cmd);
  vkCmdEndRenderPass(cmd);
  if (!chain_->end_frame(*frame)) out_of_date_ = true;
  return true;
}

}  // namespace sparsecast::view
