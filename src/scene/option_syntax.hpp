#pragma once
// Every option syntax of a scene, parsed by exactly one function each (docs/architecture.md
// lists them with the syntaxes parsed below this room: dims and voxel types in core/volume,
// transfer functions in core/transfer_function, devices in gpu/context). Each throws Error with
// a one-line message that names `option`.
#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "core/clip.hpp"
#include "core/overlay.hpp"
#include "core/render_settings.hpp"
#include "core/vec.hpp"

namespace sparsecast {

// "X,Y,Z" -> finite vector.
Vec3 parse_vec3(const std::string& text, const char* option);
// "X0:X1,Y0:Y1,Z0:Z1" -> a clip box (world units), finite, X0 < X1, Y0 < Y1, Z0 < Z1.
ClipBox parse_clip_box(const std::string& text, const char* option = "--clip");
// "WxH" -> image size within [1, 16384].
std::pair<unsigned, unsigned> parse_image_size(const std::string& text, const char* option = "--size");
// "LO:HI" -> finite LO < HI whose span is finite.
std::pair<double, double> parse_range(const std::string& text, const char* option = "--range");
// "512M", "2G", "1.5GiB", "4096" (bytes) -> bytes.
uint64_t parse_byte_size(const std::string& text, const char* option);
// "on" / "off".
bool parse_on_off(const std::string& text, const char* option);
// "auto" / "on" / "off".
CellSkipping parse_cells(const std::string& text, const char* option = "--cells");
const char* cells_name(CellSkipping cells);  // what parse_cells reads
// "+x" ... "-z": checked, kept as the token core/camera's axis_view takes.
std::string parse_axis_view(const std::string& text, const char* option = "--view");

// How a brick file is held: sparse (only needed bricks bound), dense, or auto.
enum class ResidencyMode { Auto, Sparse, Dense };
ResidencyMode parse_residency(const std::string& text, const char* option = "--residency");
const char* residency_name(ResidencyMode mode);

// --jitter: on, off, or a seed (on with that seed).
struct JitterChoice {
  bool on = false;
  bool has_seed = false;
  uint32_t seed = 1;
  bool operator==(const JitterChoice&) const = default;
};
JitterChoice parse_jitter(const std::string& text, const char* option = "--jitter");
// --gradient-opacity: "M:F,M:F,..." points, or "off" (an empty list).
std::vector<std::array<double, 2>> parse_gradient_points(const std::string& text,
                                                         const char* option = "--gradient-opacity");

// --overlay: a comma list of scale-bar, axes, colorbar (those drawn, the others not), or none.
OverlaySet parse_overlays(const std::string& text, const char* option = "--overlay");

}  // namespace sparsecast
