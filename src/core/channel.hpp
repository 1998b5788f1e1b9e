#pragma once
// The channels of a multi-channel volume (fluorescence: nuclei, membranes, a marker, ...): what a
// file says about showing each (OME-NGFF `omero.channels`, OME-TIFF `Channel` elements, the .scv
// metadata's "channels") and the palette used where it says nothing. One brick grid and pyramid
// hold every channel; a channel's voxels are stored and read on their own (formats/scv.md).
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/vec.hpp"

namespace sparsecast {

inline constexpr uint32_t kMaxChannels = 64;  // in a file (formats/scv.md)

struct ChannelDisplay {
  std::string name;                                // "" when the file names none
  std::optional<Vec3> color;                       // r, g, b in [0, 1], from the file
  std::optional<std::pair<double, double>> window; // display window (lo < hi) from the file
  bool visible = true;                             // omero "active"
};

// The palette where a file gives no colour (napari's for channel_axis): one channel grey (white);
// two magenta and green; more cycle cyan, yellow, magenta, red, green, blue.
Vec3 default_channel_color(uint32_t index, uint32_t count);

// The name shown for channel `index`: its own, else "channel <index>".
std::string channel_label(const ChannelDisplay& channel, uint32_t index);

}  // namespace sparsecast
