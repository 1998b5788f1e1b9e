#pragma once
// VolumeRenderer: the GPU side of one volume, made of one class per pass or resource (after
// VkVolume): the volume's images (a dense image, or a list of resident levels: ResidentLevel),
// the skip maps (SkipMaps), the cell map (CellMapImage) and the ray-cast pass (RayCastPass). It
// draws what it is handed; for a sparse volume, which bricks are resident and the block ranges
// that follow from them come from the streaming room (stream/sparse_volume.hpp).
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "core/camera.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"
#include "maps/block_grid.hpp"
#include "render/cell_map_image.hpp"
#include "render/neighbour_texels.hpp"
#include "render/ray_cast_pass.hpp"
#include "render/resident_level.hpp"
#include "render/skip_maps.hpp"

namespace sparsecast {

// How the renderer works, set before a volume (map_builder) or between frames.
struct RendererOptions {
  // Whether dense volumes may have a cell map (which keeps a copy of their voxels; off by
  // default, so that callers that never skip cells do not pay for it). Before upload_volume.
  bool cell_skipping = false;
  // Measurement only (sweep): the ray caster compiled without any effect code, the baseline that
  // shows an unshaded scene does not pay for the shading code's existence.
  bool without_effect_code = false;
  // Where the skip maps are built (SkipMaps; Auto: the host on a CPU device). Before a volume.
  MapBuilder map_builder = MapBuilder::Auto;
  // Sparse bricks written through the mapping where the start-up probe passes (tests run both
  // paths; SPARSECAST_COPY_UPLOAD=1 turns it off too).
  bool direct_upload = true;
  // 2 to 4 channels of a volume in memory uploaded as the components of one texel (RG or RGBA:
  // one fetch per texel for all of them; the same bits as stacked along z, which tests compare
  // by turning this off). Before upload_channels.
  bool pack_channels = true;
  // A dense one-channel volume's neighbour texels for the exact filter (render/neighbour_texels.hpp:
  // two fetches a sample instead of eight, the same bits, four times the volume's bytes), where
  // NeighbourTexels::possible. Off by default; SceneRenderer asks for it where the exact filter
  // draws on a CPU device (RenderChoices::neighbour_texels). Before upload_channels.
  bool neighbour_texels = false;
  // Which samples the maps let frames skip (the blend mode's SkipRule), set before set_lut, which
  // builds the maps by it; a frame of a mode with another rule rebuilds them by its own first.
  SkipRule skip{};
  // Screen-space tile culling of the ray cast (RayCastPass::set_tile_culling; the same bits on or
  // off): off only to compare (tests/test_tile_cull.cpp) or time the frames without it
  // (SPARSECAST_TILE_CULLING=0 turns it off too).
  bool tile_culling = true;
  // The threads the tile list is dealt to (render/tile_cull.hpp, deal_tiles; the same bits
  // whatever the order): 0 for the device's own (gpu::Context::dispatch_threads), others only
  // to compare (tests/test_tile_cull.cpp).
  unsigned dispatch_threads = 0;
};

// A sparse volume's levels: the level drawn first (its texel space is the renderer's), then at
// most one stand-in (the shader's multi-resolution path samples one coarser level).
struct SparseLevels {
  struct Level {
    uint32_t level = 0;  // pyramid level: a level-l texel is 2^l texels of level 0
    BrickGrid bricks{};
    VolumeSplit split{true, 0, 1, {}};
  };
  VolumeInfo info{};  // of the level drawn
  ValueMapping mapping{};
  unsigned block_size = 4;
  uint32_t apron = 1;  // voxels beyond a block that the residency's block ranges allow samples to read
  std::vector<Level> levels;
  // Drawn channels (issue 28): more than one are stacked along z in one image of the level drawn
  // (ResidentLevel), no stand-in; set_lut then takes one table per channel and set_block_ranges
  // channel c's ranges at [c blocks, (c + 1) blocks) (kChannelAbsent where c's bricks are not bound).
  uint32_t channels = 1;
};

class VolumeRenderer {
 public:
  explicit VolumeRenderer(gpu::Context& context);
  ~VolumeRenderer();

  // Uploads the volume and its per-block value ranges (block + apron, quantised over the value
  // range of `mapping`) for blocks of block_size^3 voxels. Call set_lut after.
  void upload_volume(const DenseVolume& volume, const ValueMapping& mapping, unsigned block_size = 4);
  // The same for several channels of one volume (equal dimensions and type), drawn together:
  // set_lut then takes one table per channel, one after another, and the frames blend them
  // (shaders/raycast_channels.glsl). At most kMaxDrawnChannels.
  void upload_channels(std::span<const DenseVolume* const> channels, const ValueMapping& mapping,
                       unsigned block_size = 4);
  uint32_t channels() const { return channels_; }
  // Makes the sparse images of these levels, nothing resident. Bricks are bound and written
  // through level(k); set_block_ranges then gives the blocks' ranges (kBlockNotResident where a
  // block's apron touches a missing brick: rendering needs a skip map) and the LOD map.
  void set_sparse_levels(const SparseLevels& levels);
  ResidentLevel& level(size_t k) { return *levels_.at(k); }
  const std::vector<std::unique_ptr<ResidentLevel>>& levels() const { return levels_; }
  // A sparse volume's block ranges (renderer blocks) and, with a stand-in, the LOD map (per
  // block, 1 = the stand-in). The maps are made on the first call and refreshed after; set_lut
  // rebuilds them.
  void set_block_ranges(std::vector<uint32_t> ranges, const std::vector<uint8_t>& lod = {});

  // Uploads the transfer-function table (4 * kLutSize floats per channel) and rebuilds the maps.
  MapBuildTimes set_lut(const std::vector<float>& lut);

  ImageRGBA render(const ViewRays& rays, const RenderSettings& s);
  // The same into `image`, whose storage is reused (a viewer's frames allocate nothing).
  void render(const ViewRays& rays, const RenderSettings& s, ImageRGBA& image);
  // The tile of `width` x `height` pixels at (x, y) of the s.width x s.height image (x, y multiples
  // of 8; the tile ends on that grid or at the image's edge): the same pixels the whole image has
  // there, bit for bit, with the device's output image only as large as the tile.
  void render_tile(const ViewRays& rays, const RenderSettings& s, unsigned x, unsigned y, unsigned width,
                   unsigned height, ImageRGBA& image);
  // One warm-up frame, then `frames` frames each timed with GPU timestamps (ms per frame).
  std::vector<double> time_frames(const ViewRays& rays, const RenderSettings& s, unsigned frames);
  // Per-frame counters from the counting variant of the shader (never the timed one).
  FrameCounters count(const ViewRays& rays, const RenderSettings& s);
  // Compiles the ray caster for these settings and a volume of `images` sparse images (with a
  // stand-in or not) on another thread, so that the first frame does not wait for it.
  void prepare_pipeline(const RenderSettings& s, uint32_t images, bool multires);

  const BlockGrid& grid() const { return grid_; }
  const SkipMaps& maps() const { return *maps_; }
  // Cell skipping (RenderSettings::cells): a dense volume of an integer type of at most
  // CellMapImage::kMaxVolumeBytes, B = 4 and options().cell_skipping; the map is built before
  // the first frame that asks for it after each table.
  const CellMapImage& cells() const { return *cells_; }
  // The bytes of the dense volume's neighbour texels (RendererOptions::neighbour_texels; 0: none).
  uint64_t neighbour_texel_bytes() const { return neighbours_ ? NeighbourTexels::bytes(info_) : 0; }
  // The variant the last frame (rendered, timed or counted) ran: its filter, skipping mode and
  // whether it skipped cells (for CellSkipping::Auto decided at the first such frame, which builds
  // the map and its verdict); what --stats reports.
  const PipelineKey& last_variant() const { return last_variant_; }
  // The tiles the last frame rendered or timed dispatched from its culled list, or
  // RayCastPass::kAllTiles where it dispatched every tile.
  uint32_t last_listed_tiles() const { return pass_.last_listed_tiles(); }
  // Whether the device filters the images of a volume of this type linearly (Filter::Linear).
  bool filters_linearly(VoxelType type) const;

  void set_options(const RendererOptions& options);
  const RendererOptions& options() const { return options_; }

 private:
  void clear_volume();
  // upload_channels' two layouts (info_ set): components of one texel, or slices along z.
  void upload_packed_channels(const std::vector<const DenseVolume*>& channels);
  void upload_stacked_channels(const std::vector<const DenseVolume*>& channels);
  bool multires() const { return levels_.size() > 1; }
  uint32_t volume_images() const { return levels_.empty() ? 1u : levels_[0]->images(); }
  // Not for Iso: the cell map follows the table's opacity, the surface its value (SkipRule).
  bool may_use_cells(const RenderSettings& s) const {
    return s.cells != CellSkipping::Off && s.blend != BlendMode::Iso && s.ess != EssMode::None && !multires() && grid_.block == 4 && channels_ == 1 &&
           cells_->available();
  }
  // Only with a built map: until then the binding holds a stand-in that would skip everything.
  bool uses_cells(const RenderSettings& s) const {
    return may_use_cells(s) && cells_->ready() && (s.cells == CellSkipping::On || cells_->pays());
  }
  PipelineKey pipeline_key(bool count_samples, const RenderSettings& s, uint32_t images, bool multires, bool dense) const;
  // Anisotropic skipping's octant maps and the cell map, built the first time a frame needs them.
  void prepare_skipping(const ViewRays& rays, const RenderSettings& s);
  void sync_opacity_table(const ViewRays& rays, const RenderSettings& s);
  shader::RayCastParams params_for(const ViewRays& rays, const RenderSettings& s);
  RayCastInputs inputs() const;

  gpu::Context& context_;
  RendererOptions options_;
  RayCastPass pass_;
  VolumeInfo info_{};
  ValueMapping mapping_{};
  BlockGrid grid_{};
  std::unique_ptr<gpu::Image> volume_;                 // a dense volume
  std::unique_ptr<NeighbourTexels> neighbours_;         // its exact filter's copy (options_.neighbour_texels)
  std::vector<std::unique_ptr<ResidentLevel>> levels_;  // a sparse one: the level drawn, then the stand-in
  uint32_t sparse_apron_ = 1;
  uint32_t channels_ = 1;  // channels drawn
  bool packed_channels_ = false;  // as the components of one texel (kSpecPackedChannels)
  std::vector<float> lut_;  // the tables the maps were last built from (by options_.skip)
  double table_step_ = 0.0;  // the nominal step the device's table is corrected for (0: lut_ as it is)
  std::unique_ptr<gpu::Image> lod_image_;
  std::unique_ptr<SkipMaps> maps_;
  std::unique_ptr<CellMapImage> cells_;
  PipelineKey last_variant_{};
  bool column_runs_ = false;  // the last prepared view's column_runs_pay (prepare_skipping)
};

}  // namespace sparsecast
