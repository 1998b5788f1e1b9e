#pragma once
// The OME-XML that OME-TIFF writers (Fiji/Bio-Formats, acquisition software) put in the first
// page's ImageDescription: the sizes, plane order and physical voxel sizes of the first Image.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/channel.hpp"
#include "core/vec.hpp"

namespace sparsecast {

struct OmePixels {
  uint32_t size_x = 0, size_y = 0, size_z = 1, size_c = 1, size_time = 1;
  std::string dimension_order = "XYZCT";  // X and Y first; the other three fastest first
  Vec3 spacing{1, 1, 1};                  // PhysicalSize*, in `unit` (a missing one is 1)
  std::string unit = "µm";
  // The Pixels' Channel elements in order (at most SizeC): Name, and Color (a signed 32-bit
  // RGBA integer) as r, g, b in 0..1.
  std::vector<ChannelDisplay> channels;

  uint64_t planes() const { return uint64_t(size_z) * size_c * size_time; }
  // The page (IFD) that holds plane (z, c, t), for planes stored one per page in DimensionOrder.
  uint64_t page(uint32_t z, uint32_t c, uint32_t t) const;
};

// nullopt when `description` is not OME-XML (an ImageJ or free-text description); an Error naming
// `what` when it is but does not parse or lacks a valid Pixels element.
std::optional<OmePixels> parse_ome_xml(const std::string& description, const std::string& what);

}  // namespace sparsecast
