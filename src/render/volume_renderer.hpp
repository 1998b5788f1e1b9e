#pragma once
#include <map>
#include <memory>
#include <vector>

#include "core/camera.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/buffer.hpp"
#include "gpu/compute_pipeline.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"
#include "shared_types.h"

namespace sparsecast {

// Fills the push constants the ray-cast shader reads (texel space; see shared_types.h).
shader::RayCastParams make_raycast_params(const VolumeInfo& volume, const ViewRays& rays,
                                          const ValueMapping& mapping,
                                          const RenderSettings& settings);

// The GPU ray caster over a dense 3D texture: upload once, then render, time or count.
class VolumeRenderer {
 public:
  explicit VolumeRenderer(gpu::Context& context);
  ~VolumeRenderer();

  void upload_volume(const DenseVolume& volume);
  void set_lut(const std::vector<float>& lut);  // 4 * kLutSize floats

  // One frame, read back.
  ImageRGBA render(const ViewRays& rays, const ValueMapping& mapping, const RenderSettings& s);
  // One warm-up frame, then `frames` frames each timed with GPU timestamps (ms per frame).
  std::vector<double> time_frames(const ViewRays& rays, const ValueMapping& mapping,
                                  const RenderSettings& s, unsigned frames);
  // Volume samples per frame, from the counting variant of the shader (never the timed one).
  uint64_t count_samples(const ViewRays& rays, const ValueMapping& mapping,
                         const RenderSettings& s);

 private:
  const gpu::ComputePipeline& pipeline(bool count_samples, bool ert);
  void ensure_output(unsigned width, unsigned height);
  void record_frame(VkCommandBuffer cmd, const gpu::ComputePipeline& p,
                    const shader::RayCastParams& params) const;

  gpu::Context& context_;
  VolumeInfo info_{};
  std::unique_ptr<gpu::Image> volume_;
  std::unique_ptr<gpu::Buffer> lut_;
  std::unique_ptr<gpu::Buffer> counters_;
  std::unique_ptr<gpu::Image> output_;
  std::unique_ptr<gpu::Buffer> readback_;
  VkSampler sampler_ = VK_NULL_HANDLE;
  std::map<std::pair<bool, bool>, std::unique_ptr<gpu::ComputePipeline>> pipelines_;
};

}  // namespace sparsecast
