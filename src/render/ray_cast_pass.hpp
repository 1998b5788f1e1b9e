#pragma once
// RayCastPass: the ray-cast compute pass (after VkVolume's one class per GPU pass). It owns what
// only the pass reads (the 1D and 2D tables, the effects, the counters, the output image) and its
// pipelines, one per variant (PipelineKey, every specialisation constant), compiled ahead on a
// worker when asked. The volume's images and the skip maps are given each time a frame is
// recorded (RayCastInputs), as Granite binds resources at record time; the binding table is
// stated once (binding_types) and checked against the shaders' own declarations by
// tests/test_shared_layout.cpp.
#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <thread>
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
#include "render/cell_map_image.hpp"
#include "render/skip_maps.hpp"
#include "shared_types.h"

namespace sparsecast {

// Fills the push constants the ray-cast shader reads (texel space; see shared_types.h).
shader::RayCastParams make_raycast_params(const VolumeInfo& volume, const ViewRays& rays,
                                          const ValueMapping& mapping,
                                          const RenderSettings& settings, unsigned block_size);

// Fills the effects buffer the ray-cast shader reads (shared_types.h, EffectParams).
// The clip (core/clip.hpp) goes there too, in texel space (read where RayCastParams.flags has kFlagClip),
// and the iso value's table position (BlendMode::Iso).
shader::EffectParams make_effect_params(const ViewRays& rays, const ValueMapping& mapping, const RenderSettings& settings);

struct FrameCounters {
  uint64_t volume_samples = 0;  // trilinear volume samples
  uint64_t map_samples = 0;     // occupancy/distance-map samples
  uint64_t skipped_samples = 0; // sample positions leapt over (blocks skipped, cells not fetched)
  uint64_t rays = 0;            // rays (pixels) traced
  // Subgroup steps that ran the sample path / a map lookup (any number of active lanes): the
  // samples per step are the lanes doing useful work per SIMD vector step (8 at most on lavapipe).
  uint64_t sample_steps = 0;
  uint64_t map_steps = 0;
};

// One ray-cast pipeline per value of every specialisation constant (and the build it is made from).
struct PipelineKey {
  bool count_samples = false, early_ray_termination = false;
  EssMode ess = EssMode::None;
  bool shading = false, gradient_opacity = false, jitter = false, transfer_2d = false;
  bool without_effect_code = false;
  uint32_t volume_images = 1;
  bool multires = false;
  Filter filter = Filter::Exact;
  bool cells = false, column_runs = false;
  BlendMode blend = BlendMode::Composite;
  uint32_t channels = 1;  // channels drawn (stacked along z, ChannelParams)
  bool packed_channels = false;  // ... or the components of one texel (kSpecPackedChannels)
  bool opacity_table = false;    // kSpecOpacityTable (RenderSettings::opacity_table)
  bool visible_runs = false;     // kSpecVisibleRuns (VolumeRenderer::pipeline_key: a dense volume)
  bool neighbour_texels = false; // kSpecNeighbourTexels (the exact filter from RayCastInputs::neighbours)
  auto operator<=>(const PipelineKey&) const = default;
};

// What a frame reads besides the pass's own resources, given when it is recorded.
struct RayCastInputs {
  std::array<VkImageView, shader::kMaxVolumeImages> volume{};  // the images along z (VolumeSplit)
  uint32_t images = 1;                                         // how many of them hold the volume
  VkImageView stand_in = VK_NULL_HANDLE;  // the coarse level (multi-resolution); null: volume[0]
  VkImageView lod = VK_NULL_HANDLE;       // the LOD map; null: any valid image (never read)
  VkImageView neighbours = VK_NULL_HANDLE;  // the dense volume's neighbour texels; null: none
  const SkipMaps* maps = nullptr;
  const CellMapImage* cells = nullptr;
};

class RayCastPass {
 public:
  explicit RayCastPass(gpu::Context& context);
  ~RayCastPass();
  RayCastPass(const RayCastPass&) = delete;
  RayCastPass& operator=(const RayCastPass&) = delete;

  // The binding table, binding k's type at k.
  static std::span<const VkDescriptorType> binding_types();
  // The nearest sampler (also the device map builder's occupancy pass reads through it).
  VkSampler nearest_sampler() const { return sampler_; }

  // Uploads the transfer-function tables, one per channel drawn (4 * kLutSize floats each, at
  // most kMaxDrawnChannels).
  void set_lut(const std::vector<float>& lut);
  // Where the channels drawn lie in the volume images (read by variants with key.channels > 1).
  void set_channels(const shader::ChannelParams& channels);
  // The effects (and 2D table), the clip and the iso value that the next frames read.
  void set_effects(const ViewRays& rays, const ValueMapping& mapping, const RenderSettings& settings);
  // Compiles this variant on another thread, so that a first frame does not wait for it (the
  // caller uploads meanwhile); the next frame that needs it takes it.
  void prepare(const PipelineKey& key);

  // `width` x `height` pixels from (params.tile_x, params.tile_y) into `image` (0: the whole image).
  void render(const PipelineKey& key, const RayCastInputs& in, const shader::RayCastParams& params, ImageRGBA& image,
              unsigned width = 0, unsigned height = 0);
  // One warm-up frame, then `frames` frames each timed with GPU timestamps (ms per frame).
  std::vector<double> time(const PipelineKey& key, const RayCastInputs& in, const shader::RayCastParams& params,
                           unsigned frames);
  // key.count_samples must be set: the counting variant, never the timed one. It traces every
  // ray (no tile culling), so the counts, rays among them, are the frame's.
  FrameCounters count(const PipelineKey& key, const RayCastInputs& in, const shader::RayCastParams& params);

  // Tile culling (render/tile_cull.hpp, on by default): render and time dispatch only the 8x8
  // tiles whose rays may meet the volume's box and clear the rest to what a missing ray stores;
  // the same bits either way (tests/test_tile_cull.cpp compares them).
  void set_tile_culling(bool on) { tile_culling_ = on; }
  bool tile_culling() const { return tile_culling_; }
  // The threads the list is dealt to (deal_tiles): 0 for the device's (gpu::Context::dispatch_threads).
  void set_dispatch_threads(unsigned threads);
  static constexpr uint32_t kAllTiles = 0xffffffffu;
  // The tiles the last frame rendered or timed dispatched from the list, or kAllTiles where it
  // dispatched every tile (the whole grid, or on lavapipe every tile as a list dealt to its threads).
  uint32_t last_listed_tiles() const { return last_listed_; }

 private:
  const gpu::ComputePipeline& pipeline(const PipelineKey& key);
  std::unique_ptr<gpu::ComputePipeline> make_pipeline(const PipelineKey& key) const;
  void join_prepared();
  gpu::Bindings bindings(const PipelineKey& key, const RayCastInputs& in) const;
  void ensure_output(unsigned width, unsigned height);
  // Writes the tile list of a frame of `width` x `height` pixels (0: the image's size) into
  // tiles_: how many tiles it lists, or kAllTiles where the whole grid is dispatched.
  uint32_t list_tiles(const shader::RayCastParams& params, unsigned width = 0, unsigned height = 0);
  // Dispatches `width` x `height` pixels (0: the image's size) from the params' tile origin: the
  // whole grid, or (`listed` tiles) clears the output and dispatches the tiles of tiles_.
  void record(VkCommandBuffer cmd, const gpu::ComputePipeline& p, const PipelineKey& key, const RayCastInputs& in,
              const shader::RayCastParams& params, unsigned width, unsigned height, uint32_t listed,
              std::span<const VkBufferImageCopy> zero_regions) const;
  // The output tiles of a `width` x `height` frame were all written (dirty_).
  void mark_written(unsigned width, unsigned height);

  gpu::Context& context_;
  VkSampler sampler_ = VK_NULL_HANDLE;         // nearest
  VkSampler linear_sampler_ = VK_NULL_HANDLE;  // Filter::Linear's reads of the volume
  // The linear filter's cell margin's device part (raycast_common.glsl cellVisible): 2^-subTexelPrecisionBits.
  float cell_margin_ = 0;
  std::unique_ptr<gpu::Image> lut_;  // the table the ray caster reads (kLutSize x 1, RGBA32F)
  std::unique_ptr<gpu::Buffer> counters_, effects_, lut2d_, channels_;
  std::unique_ptr<gpu::Buffer> tiles_;  // tile culling's list (kBindingTiles), host-visible
  bool tile_culling_ = true;
  bool culling_off_by_env_ = false;  // SPARSECAST_TILE_CULLING=0 (for timing against no culling)
  unsigned dispatch_threads_ = 1;     // the threads the list is dealt to (gpu::Context::dispatch_threads)
  uint32_t last_listed_ = kAllTiles;
  // EffectParams::table_prefix.x of the table set (set_lut), kept across set_effects' rewrites.
  float table_prefix_ = -1.0f;
  // Per 8x8 tile of the output image: 1 = it may hold non-zero texels (written by rays, or fresh).
  std::vector<uint8_t> dirty_;
  uint32_t tiles_w_ = 0, tiles_h_ = 0;
  std::unique_ptr<gpu::Buffer> zeros_;               // zeros for one band of tiles (copy source)
  std::vector<VkBufferImageCopy> zero_regions_;      // the next frame's tiles to zero (list_tiles)
  std::unique_ptr<gpu::Image> output_;
  std::unique_ptr<gpu::Buffer> readback_;
  std::map<PipelineKey, std::unique_ptr<gpu::ComputePipeline>> pipelines_;
  std::thread preparing_;
  PipelineKey prepared_key_{};
  std::unique_ptr<gpu::ComputePipeline> prepared_;
};

}  // namespace sparsecast
