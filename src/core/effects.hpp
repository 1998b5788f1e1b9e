#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/transfer_function.hpp"
#include "core/vec.hpp"

namespace sparsecast {

// Optional effects of a scene (issue 6). Each one the GPU renders only in a pipeline variant
// specialised for it (shared_types.h, kSpecShading ...), so a scene pays only for what it asks
// for; the CPU oracle implements the same formulas in double precision.
struct Light {
  bool headlight = true;     // towards the eye along each ray (direction ignored)
  Vec3 direction{0, 0, -1};  // world direction towards the light (normalised on use)
  std::array<double, 3> colour{1, 1, 1};
};

struct Effects {
  // Blinn-Phong shading from the gradient (central differences at +-1 voxel, world units),
  // two-sided: rgb (ambient + diffuse sum n.l) + specular sum (n.h)^shininess.
  bool shading = false;
  double ambient = 0.3, diffuse = 0.7, specular = 0.25, shininess = 32.0;
  std::vector<Light> lights;  // empty: one white headlight
  // Gradient-magnitude opacity (the value x gradient-magnitude 2D transfer function, separable):
  // a sample's opacity is multiplied by f(|grad|), f linear between the points [magnitude,
  // factor] (magnitude in data units per world unit, factor in [0, 1]), clamped outside them.
  bool gradient_opacity = false;
  std::vector<std::array<double, 2>> gradient_points;
  // Jittered ray starts: each pixel's samples move forward by a hashed fraction of a step
  // (deterministic per pixel and seed), trading banding for noise.
  bool jitter = false;
  uint32_t jitter_seed = 1;
  // 2D transfer function (value x gradient magnitude, as Kniss et al.): rows of 1D functions at
  // increasing gradient magnitudes (data units per world unit), mixed linearly between rows and
  // clamped to the first and last. Visibility is decided first by the 1D table, which the app
  // sets to the rows' maximum (transfer_2d_envelope), so occupancy and skipping stay exact.
  bool transfer_2d = false;
  std::vector<double> transfer_2d_gradients;
  std::vector<TransferFunction> transfer_2d_rows;

  bool needs_gradient() const { return shading || gradient_opacity || transfer_2d; }
  // Voxels beyond its block that a sample may read: the trilinear footprint (1), and with
  // gradients the footprints at +-1 voxel (2 = shader::kEffectApronVoxels).
  unsigned apron_voxels() const { return needs_gradient() ? 2u : 1u; }
  bool any() const { return shading || gradient_opacity || jitter || transfer_2d; }
};

// Checks values (finite, in range, sorted gradient points); throws Error with a one-line reason.
void validate(const Effects& effects);

// The lights that shading uses: `lights`, or one white headlight when there are none.
std::vector<Light> effective_lights(const Effects& effects);

// The gradient-opacity table the shader interpolates: n entries, entry k at magnitude
// k * table_max / (n - 1), table_max = the largest point's magnitude (1 when it is 0).
std::vector<float> build_gradient_table(const Effects& effects, unsigned n, double& table_max);

// The 2D function's rows as tables over the mapping (rows x lut_size RGBA floats, row-major).
std::vector<float> build_transfer_2d_lut(const Effects& effects, const ValueMapping& mapping, unsigned lut_size);
// Per entry and channel the maximum over the rows: the 1D table that gates visibility (an entry
// has non-zero opacity exactly where some row has), for the occupancy map and needed bricks.
std::vector<float> transfer_2d_envelope(const std::vector<float>& lut_2d, size_t rows, unsigned lut_size);

// lowbias32, as hashU32 in shaders/raycast_effects.glsl.
uint32_t hash_u32(uint32_t x);
// The jitter fraction j in [0, 1) of pixel (px, py): 24 bits, exact in float.
double jitter_offset(uint32_t px, uint32_t py, uint32_t seed);

}  // namespace sparsecast
