#include "gpu/image.hpp"

#include <string>

#include "util/error.hpp"
#include "gpu/context.hpp"
#include "gpu/vk_check.hpp"

namespace sparsecast::gpu {

VkImageView create_color_view(VkDevice device, VkImage image, VkImageViewType type, VkFormat format) {
  VkImageViewCreateInfo info{VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO};
  info.image = image;
  info.viewType = type;
  info.format = format;
  info.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
  VkImageView view = VK_NULL_HANDLE;
  check_vk(vkCreateImageView(device, &info, nullptr, &view), "vkCreateImageView");
  return view;
}

VkImage create_checked_image(const Context& context, VkImageType type, VkFormat format, VkExtent3D extent,
                             VkImageUsageFlags usage, VkImageCreateFlags flags, const char* unsupported) {
  VkImageFormatProperties format_props;
  if (vkGetPhysicalDeviceImageFormatProperties(context.physical_device(), format, type, VK_IMAGE_TILING_OPTIMAL, usage,
                                               flags, &format_props) != VK_SUCCESS)
    throw Error(unsupported);
  if (extent.width > format_props.maxExtent.width || extent.height > format_props.maxExtent.height ||
      extent.depth > format_props.maxExtent.depth)
    throw Error(std::string(flags & VK_IMAGE_CREATE_SPARSE_BINDING_BIT ? "sparse image of " : "image of ") +
                std::to_string(extent.width) + "x" + std::to_string(extent.height) + "x" + std::to_string(extent.depth) +
                " exceeds the device limit of " + std::to_string(format_props.maxExtent.width) + "x" +
                std::to_string(format_props.maxExtent.height) + "x" + std::to_string(format_props.maxExtent.depth));
  VkImageCreateInfo info{VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
  info.flags = flags;
  info.imageType = type;
  info.format = format;
  info.extent = extent;
  info.mipLevels = 1;
  info.arrayLayers = 1;
  info.samples = VK_SAMPLE_COUNT_1_BIT;
  info.tiling = VK_IMAGE_TILING_OPTIMAL;
  info.usage = usage;
  info.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  info.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
  VkImage image = VK_NULL_HANDLE;
  check_vk(vkCreateImage(context.device(), &info, nullptr, &image),
           flags & VK_IMAGE_CREATE_SPARSE_BINDING_BIT ? "vkCreateImage (sparse)" : "vkCreateImage");
  return image;
}

Image::Image(const Context& context, VkImageType type, VkFormat format, VkExtent3D extent,
             VkImageUsageFlags usage)
    : device_(context.device()), format_(format), extent_(extent) {
  image_ = create_checked_image(context, type, format, extent, usage, 0,
                                "the Vulkan device does not support this image format and usage");
  try {
    VkMemoryRequirements req;
    vkGetImageMemoryRequirements(device_, image_, &req);
    VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    alloc.allocationSize = req.size;
    alloc.memoryTypeIndex =
        context.find_memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
    check_vk(vkAllocateMemory(device_, &alloc, nullptr, &memory_), "vkAllocateMemory (image)");
    check_vk(vkBindImageMemory(device_, image_, memory_, 0), "vkBindImageMemory");
    view_ = create_color_view(device_, image_, type == VK_IMAGE_TYPE_3D ? VK_IMAGE_VIEW_TYPE_3D : VK_IMAGE_VIEW_TYPE_2D,
                              format);
  } catch (...) {
    release();
    throw;
  }
}

Image::~Image() { release(); }

void Image::release() {
  if (view_) vkDestroyImageView(device_, view_, nullptr);
  if (image_) vkDestroyImage(device_, image_, nullptr);
  if (memory_) vkFreeMemory(device_, memory_, nullptr);
  view_ = VK_NULL_HANDLE;
  image_ = VK_NULL_HANDLE;
  memory_ = VK_NULL_HANDLE;
}

void Image::transition(VkCommandBuffer cmd, VkImageLayout from, VkImageLayout to) const {
  VkImageMemoryBarrier barrier{VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
  barrier.srcAccessMask = VK_ACCESS_MEMORY_WRITE_BIT;
  barrier.dstAccessMask = VK_ACCESS_MEMORY_READ_BIT | VK_ACCESS_MEMORY_WRITE_BIT;
  barrier.oldLayout = from;
  barrier.newLayout = to;
  barrier.srcQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
  barrier.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
  barrier.image = image_;
  barrier.subresourceRange = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 1, 0, 1};
  vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT,
                       0, 0, nullptr, 0, nullptr, 1, &barrier);
}

}  // namespace sparsecast::gpu
