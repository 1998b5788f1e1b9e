#pragma once
#include <vulkan/vulkan.h>

namespace sparsecast::gpu {
class Context;

// A view of the whole colour image (one mip level, one layer); throws Error.
VkImageView create_color_view(VkDevice device, VkImage image, VkImageViewType type, VkFormat format);

// Creates an image with one mip level and one layer (optimal tiling, exclusive, undefined
// layout) after checking that the device supports the format with this usage and these flags
// (`unsupported`: the error then) and that the extent fits the device's maximum for it. Shared
// by Image and SparseImage, which bind memory differently. Throws Error.
VkImage create_checked_image(const Context& context, VkImageType type, VkFormat format, VkExtent3D extent,
                             VkImageUsageFlags usage, VkImageCreateFlags flags, const char* unsupported);

// A dense (fully bound) image with one mip level and a view, 2D or 3D. Sparse images get their
// own class (they are created and bound differently).
class Image {
 public:
  Image(const Context& context, VkImageType type, VkFormat format, VkExtent3D extent,
        VkImageUsageFlags usage);
  ~Image();
  Image(const Image&) = delete;
  Image& operator=(const Image&) = delete;

  VkImage handle() const { return image_; }
  VkImageView view() const { return view_; }
  VkFormat format() const { return format_; }
  VkExtent3D extent() const { return extent_; }

  // Records a full-image layout transition with a conservative (all commands) barrier.
  void transition(VkCommandBuffer cmd, VkImageLayout from, VkImageLayout to) const;

 private:
  void release();
  VkDevice device_;
  VkImage image_ = VK_NULL_HANDLE;
  VkDeviceMemory memory_ = VK_NULL_HANDLE;
  VkImageView view_ = VK_NULL_HANDLE;
  VkFormat format_;
  VkExtent3D extent_;
};

}  // namespace sparsecast::gpu
