#include "reference/reference_raycaster.hpp"

#include <tbb/parallel_for.h>

#include <atomic>

#include "reference/oracle.hpp"
#include "util/error.hpp"

namespace sparsecast {
using reference_detail::Oracle;

namespace {
// Pixel (px, py) -> ray, as generateRay() in shaders/raycast_common.glsl.
void pixel_ray(const ViewRays& rays, const RenderSettings& settings, unsigned px, unsigned py, Vec3& origin, Vec3& dir) {
  const double ndc_x = 2.0 * (px + 0.5) / settings.width - 1.0;
  const double ndc_y = 1.0 - 2.0 * (py + 0.5) / settings.height;
  if (rays.ortho) {
    origin = rays.eye + ndc_x * rays.right + ndc_y * rays.up;
    dir = rays.forward;
  } else {
    origin = rays.eye;
    dir = rays.forward + ndc_x * rays.right + ndc_y * rays.up;
  }
  dir = normalize(dir);
}
}  // namespace

namespace {
ReferenceResult render_oracle(const Oracle& oracle, const ViewRays& rays, const RenderSettings& settings,
                              const ReferenceOccupancy* occupancy);
}  // namespace

ReferenceResult reference_render(const DenseVolume& volume, const std::vector<float>& lut,
                                 const ValueMapping& mapping, const ViewRays& rays,
                                 const RenderSettings& settings, const ReferenceStandIn* stand_in,
                                 const ReferenceOccupancy* occupancy) {
  validate(settings);
  if (lut.size() != 4 * size_t(shader::kLutSize)) throw Error("reference_render: one table expected");
  return render_oracle(Oracle(volume, lut, mapping, settings, stand_in, rays.spacing), rays, settings, occupancy);
}

ReferenceResult reference_render_channels(const std::vector<const DenseVolume*>& channels,
                                          const std::vector<float>& luts, const ValueMapping& mapping,
                                          const ViewRays& rays, const RenderSettings& settings,
                                          const ReferenceOccupancy* occupancy) {
  validate(settings);
  if (channels.empty() || luts.size() != 4 * size_t(shader::kLutSize) * channels.size())
    throw Error("reference_render_channels: one table per channel expected");
  if (settings.effects.needs_gradient() && channels.size() > 1)
    throw Error("reference_render_channels: effects draw one channel");
  return render_oracle(Oracle(*channels[0], luts, mapping, settings, nullptr, rays.spacing, channels), rays, settings, occupancy);
}

namespace {
ReferenceResult render_oracle(const Oracle& oracle, const ViewRays& rays, const RenderSettings& settings,
                              const ReferenceOccupancy* occupancy) {
  ReferenceResult result;
  result.image = ImageRGBA(settings.width, settings.height);
  std::atomic<uint64_t> total{0}, total_occupied{0};
  tbb::parallel_for(0u, settings.height, [&](unsigned py) {
    uint64_t samples = 0, in_occupied = 0;
    for (unsigned px = 0; px < settings.width; ++px) {
      Vec3 origin, dir;
      pixel_ray(rays, settings, px, py, origin, dir);
      double rgba[4];
      oracle.trace(px, py, origin, dir, rays.spacing, rgba, samples, occupancy, &in_occupied);
      float* out = result.image.at(px, py);
      for (int c = 0; c < 4; ++c) out[c] = float(rgba[c]);
    }
    total += samples;
    total_occupied += in_occupied;
  });
  result.samples = total;
  result.samples_in_occupied = total_occupied;
  return result;
}
}  // namespace

std::array<double, 4> reference_pixel(const DenseVolume& volume, const std::vector<float>& lut,
                                      const ValueMapping& mapping, const ViewRays& rays,
                                      const RenderSettings& settings, unsigned px, unsigned py) {
  validate(settings);
  if (px >= settings.width || py >= settings.height) throw Error("reference_pixel: pixel outside the image");
  Oracle oracle(volume, lut, mapping, settings, nullptr, rays.spacing);
  Vec3 origin, dir;
  pixel_ray(rays, settings, px, py, origin, dir);
  std::array<double, 4> rgba{};
  uint64_t samples = 0;
  oracle.trace(px, py, origin, dir, rays.spacing, rgba.data(), samples);
  return rgba;
}

}  // namespace sparsecast
