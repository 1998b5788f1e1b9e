#pragma once
// Overlays of a published picture (issue 33 item 3): a scale bar in the spacing's unit, an axes
// triad, a colour bar per table drawn. Drawn into the ray caster's image after it is rendered, in
// image coordinates: every pixel's colour depends only on its position in the whole image (the
// layout is computed for the whole image, each primitive decides per pixel), so a tile drawn with
// its offset gets the whole image's pixels (render --tile) and the viewer, render and movie the
// same look.
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/image.hpp"
#include "core/transfer_function.hpp"

namespace sparsecast {

// The unit of the volume's spacing, as far as the input says (OME-Zarr axes, NIfTI xyzt_units)
// or the scene file gives it; Unknown labels the scale bar "units".
enum class LengthUnit { Unknown, Nanometre, Micrometre, Millimetre, Centimetre, Metre };
// "nm", "um", "µm", "micrometer", "mm", "cm", "m", their long names, "units" (Unknown); else Error
// naming `what`.
LengthUnit parse_length_unit(const std::string& text, const std::string& what);
// The same without an error: Unknown for anything else (a file's metadata).
LengthUnit length_unit_or_unknown(const std::string& text);
const char* length_unit_name(LengthUnit unit);  // "nm", "µm", "mm", "cm", "m", "units"

struct OverlaySet {
  bool scale_bar = false, axes = false, colorbar = false;
  bool any() const { return scale_bar || axes || colorbar; }
  bool operator==(const OverlaySet&) const = default;
};

// One colour bar: the table over [lo, hi] (the table's range, or a channel's window).
struct ColorBar {
  TransferFunction tf;
  double lo = 0, hi = 1;
};

// What the overlays are drawn from: the whole image's size and camera, the spacing's unit, the bars.
struct OverlayInputs {
  OverlaySet show;
  Camera camera;
  unsigned width = 0, height = 0;
  LengthUnit unit = LengthUnit::Unknown;
  std::vector<ColorBar> bars;
};

// The largest 1, 2 or 5 times a power of ten that is at most `value` (> 0, finite).
double round_length_125(double value);
// World units (the spacing's unit) per pixel: the orthographic height over the image height, or
// for a perspective camera the same at the camera's target (2 d tan(fov / 2) / height).
double world_per_pixel(const Camera& camera, unsigned height);

// The scale bar's place in the image: `length` world units drawn as `pixels` pixels (round(length /
// world_per_pixel)), the bar's columns [x0, x0 + pixels) and rows [y0, y0 + thickness), its label.
struct ScaleBarLayout {
  double length = 0;
  int pixels = 0, x0 = 0, y0 = 0, thickness = 0;
  std::string label;
};
std::optional<ScaleBarLayout> scale_bar_layout(const OverlayInputs& in);  // none where it would not fit

// The colour of a bar at value v: the table's colour times its opacity over the bar's largest
// opacity (so a table of low per-step opacity still shows its shape), opaque.
std::array<double, 3> color_bar_rgb(const ColorBar& bar, double value);

// Draws the overlays in.show names into `tile`, whose pixel (0, 0) is pixel (x0, y0) of the whole
// in.width x in.height image. Pixels the overlays leave are unchanged.
void draw_overlays(ImageRGBA& tile, unsigned x0, unsigned y0, const OverlayInputs& in);

}  // namespace sparsecast
