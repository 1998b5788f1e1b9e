#pragma once
#include <array>
#include <string>
#include <vector>

#include "core/voxel_type.hpp"

namespace sparsecast {

// A 1D transfer function: control points in raw data units with RGBA in [0, 1], linear between
// points, clamped to the end points outside them. Opacity is defined for a step of one voxel.
struct TransferFunction {
  struct Point {
    double value;
    std::array<double, 4> rgba;
  };
  std::vector<Point> points;  // sorted by value; equal values make a step (right-continuous)

  std::array<double, 4> evaluate(double value) const;

  // {"points": [[value, r, g, b, a], ...]}; throws Error naming the problem.
  static TransferFunction from_json_text(const std::string& text, const std::string& origin);
  static TransferFunction from_file(const std::string& path);
  // "ramp:LO:HI": grey (r = g = b = 1) with opacity 0 at LO rising linearly to 1 at HI.
  static TransferFunction ramp(double lo, double hi);
  // A channel's look (issue 28: a colour times a window): opacity 0 up to LO, ((v - LO) / (HI -
  // LO))^gamma inside the window, 1 from HI on, colour `rgb` throughout. gamma 1 is the ramp's
  // two points; another gamma is the curve at 257 points, linear between them (exactly 0 at LO
  // and 1 at HI). LO < HI and gamma > 0, else Error.
  static TransferFunction window(std::array<double, 3> rgb, double lo, double hi, double gamma = 1.0);
  // Either "ramp:LO:HI" or a path to a JSON file.
  static TransferFunction parse_option(const std::string& option);
};

// Maps a texel value (what the shader reads, see texel_value) to a position in the lookup table:
// lut_index = texel * scale + offset, table entry k at data value lo + k * (hi - lo) / (N - 1).
struct ValueMapping {
  double lo = 0, hi = 1;  // data range covered by the table
  double scale = 1, offset = 0;
};
ValueMapping make_value_mapping(VoxelType type, double lo, double hi, unsigned lut_size);

// Samples the transfer function at the table's N entries (RGBA floats, 4 * N values).
std::vector<float> build_lut(const TransferFunction& tf, const ValueMapping& mapping,
                             unsigned lut_size);

}  // namespace sparsecast
