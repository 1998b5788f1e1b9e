#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/camera.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"

namespace sparsecast {

// The CPU oracle: a scalar, double-precision twin of shaders/raycast.comp (same ray generation,
// slab test, Eqns 2-4, manual trilinear sampling, table lookup, opacity correction and
// compositing). Tests compare the GPU against it; it is not meant to be fast.
struct ReferenceResult {
  ImageRGBA image;
  uint64_t samples = 0;  // volume samples taken (as the GPU's stats variant counts them)
  // Of those, the samples whose block (floor(u / B) clamped to the map, the shader's blockOf) an
  // occupancy map marks occupied: what a skipping variant takes, since it reads the map at every
  // block it enters and samples only occupied ones. Counted only when an occupancy is given.
  uint64_t samples_in_occupied = 0;
};

// An occupancy map (0 = occupied, as occupancy_map()) on the renderer's block grid.
struct ReferenceOccupancy {
  const std::vector<uint8_t>* occupancy = nullptr;
  unsigned block = 4;
  Dims map{};
};

// Multi-resolution reference: samples in blocks (B^3, the renderer's grid: floor(u / B) clamped
// to the map) with lod[block] != 0 read `coarse` at u * scale instead of the volume.
struct ReferenceStandIn {
  const DenseVolume* coarse = nullptr;
  const std::vector<uint8_t>* lod = nullptr;
  unsigned block = 4;
  Dims map{};
  double scale = 0.5;
};

ReferenceResult reference_render(const DenseVolume& volume, const std::vector<float>& lut,
                                 const ValueMapping& mapping, const ViewRays& rays,
                                 const RenderSettings& settings, const ReferenceStandIn* stand_in = nullptr,
                                 const ReferenceOccupancy* occupancy = nullptr);

// Several channels of one volume drawn together (equal dimensions; `luts` one table per channel,
// one after another): the twin of shaders/raycast_channels.glsl. Samples count every channel's.
ReferenceResult reference_render_channels(const std::vector<const DenseVolume*>& channels,
                                          const std::vector<float>& luts, const ValueMapping& mapping,
                                          const ViewRays& rays, const RenderSettings& settings,
                                          const ReferenceOccupancy* occupancy = nullptr);

// One pixel of reference_render (premultiplied RGBA), for images too large to render whole on
// the CPU (the 4096 x 4096 stability test checks a sample of pixels).
std::array<double, 4> reference_pixel(const DenseVolume& volume, const std::vector<float>& lut,
                                      const ValueMapping& mapping, const ViewRays& rays,
                                      const RenderSettings& settings, unsigned px, unsigned py);

}  // namespace sparsecast
