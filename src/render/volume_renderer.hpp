#pragma once
#include <atomic>
#include <functional>
#include <thread>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <compare>
#include <unordered_map>
#include <vector>

#include "maps/block_grid.hpp"
#include "render/cell_map_image.hpp"
#include "render/skip_maps.hpp"
#include "core/camera.hpp"
#include "maps/residency.hpp"
#include "core/image.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/volume.hpp"
#include "gpu/buffer.hpp"
#include "gpu/compute_pipeline.hpp"
#include "gpu/context.hpp"
#include "gpu/image.hpp"
#include "gpu/sparse_image.hpp"
#include "io/scv_reader.hpp"
#include "shared_types.h"

namespace sparsecast {

// Fills the push constants the ray-cast shader reads (texel space; see shared_types.h).
shader::RayCastParams make_raycast_params(const VolumeInfo& volume, const ViewRays& rays,
                                          const ValueMapping& mapping,
                                          const RenderSettings& settings, unsigned block_size);

// Fills the effects buffer the ray-cast shader reads (shared_types.h, EffectParams).
shader::EffectParams make_effect_params(const ViewRays& rays, const ValueMapping& mapping, const Effects& effects);

// What a residency change did (sparse volumes).
struct ResidencyStats {
  uint64_t bricks_bound = 0, bricks_unbound = 0, bytes_uploaded = 0;
  double bind_ms = 0, upload_ms = 0;  // host wall time
  bool direct = false;                // written through the mapping (see SparseImage::write_page)
  uint64_t bricks_failed = 0;         // could not be read (corrupt): left out, counted missing
  uint64_t coarse_bricks_failed = 0;  // of them, bricks of the coarse stand-in
  std::string first_error;
  // Accumulates another update: counts and times add up, the first error stays the first.
  void add(const ResidencyStats& s) {
    bricks_bound += s.bricks_bound;
    bricks_unbound += s.bricks_unbound;
    bytes_uploaded += s.bytes_uploaded;
    bind_ms += s.bind_ms;
    upload_ms += s.upload_ms;
    direct = direct || s.direct;
    bricks_failed += s.bricks_failed;
    coarse_bricks_failed += s.coarse_bricks_failed;
    if (first_error.empty()) first_error = s.first_error;
  }
};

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

// The GPU ray caster over a dense 3D texture, with the occupancy and Chebyshev distance maps
// that empty-space skipping reads. Upload once; set_lut rebuilds the maps (one occupancy pass and
// three distance passes on the GPU); then render, time or count.
class VolumeRenderer {
 public:
  explicit VolumeRenderer(gpu::Context& context);
  ~VolumeRenderer();

  // Uploads the volume and its per-block value ranges (block + apron, quantised over the value
  // range of `mapping`) for blocks of block_size^3 voxels.
  void upload_volume(const DenseVolume& volume, const ValueMapping& mapping, unsigned block_size = 4);
  // Sparse residency (issue 5): level `level` of a brick file in a sparse partially-resident
  // image whose page shape is the file's brick shape; only bricks with resident[i] != 0 are bound
  // and uploaded. Blocks whose apron touches any other brick are marked not resident (empty), so
  // no sample reads an unbound page; rendering therefore needs a skip map (--ess block or
  // chebyshev). `reader` must outlive the renderer's use of this volume. Call set_lut after.
  // `split` (plan_split) says how many sparse images along z hold the level. `coarse`
  // (optional): a coarser level of the same file, one sparse image with the given bricks
  // resident, that stands in wherever fine bricks are missing (multi-resolution; plan_multires).
  // `summaries` (and CoarseStandIn::summaries): the level's block summaries packed over `mapping`
  // (ScvReader::read_block_ranges, the file's 4^3 blocks or merged into blocks of at most the
  // renderer's size) where the caller has them already; empty: the file's 4^3 ones, read here.
  struct CoarseStandIn {
    uint32_t level = 0;
    std::vector<uint8_t> resident;
    LevelSummaries summaries;
  };
  ResidencyStats upload_sparse(const ScvReader& reader, uint32_t level, const ValueMapping& mapping,
                               unsigned block_size, const std::vector<uint8_t>& resident,
                               const VolumeSplit& split = {true, 0, 1, {}}, const CoarseStandIn* coarse = nullptr,
                               LevelSummaries summaries = {});
  // Voxels beyond a block that samples read (Effects::apron_voxels): blocks whose apron of this
  // width touches a missing brick are marked not resident. Set before upload_sparse, and plan
  // the resident bricks with needed_bricks(..., the same apron).
  void set_sparse_apron(uint32_t voxels) { sparse_apron_ = voxels; }
  // The opacity prefix (opacity_prefix) of the table that the residency plan was made for: with a
  // stand-in, blocks empty at the fine level under it are not substituted (the dense image draws
  // nothing there; see multires_block_ranges). Empty: every non-resident block is substituted.
  // Set before upload_sparse, and again with each re-plan for a new table.
  void set_residency_prefix(std::vector<uint32_t> prefix) { residency_prefix_ = std::move(prefix); }
  // Blocks occupied at the fine level under that table that no level draws (neither their fine
  // bricks nor their stand-in footprint resident): holes in the image. plan_stream promises 0;
  // bricks that cannot be read (corrupt) make some. Counted at every residency change.
  uint64_t uncovered_blocks() const { return uncovered_blocks_; }
  bool multires() const { return coarse_image_ != nullptr; }
  const std::vector<uint8_t>& lod_map() const { return lod_; }  // per renderer block, 1 = coarse
  uint64_t coarse_resident_bytes() const {
    return coarse_image_ ? coarse_image_->resident_pages() * coarse_image_->page_bytes() : 0;
  }
  // A brick's texels, decoded ahead of its upload (by the streaming engine's workers, while
  // frames render): read, CRC-checked, decompressed and prepared as the upload would; `error`
  // when it could not be read.
  struct DecodedBrick {
    std::vector<uint8_t> texels;
    std::string error;
  };
  using DecodedBricks = std::unordered_map<uint64_t, DecodedBrick>;  // by brick_key
  static uint64_t brick_key(uint32_t level, uint32_t brick) { return uint64_t(level) << 32 | brick; }
  // Safe from several threads (ScvReader reads with pread).
  static DecodedBrick decode_brick(const ScvReader& reader, uint32_t level, uint32_t brick);
  // Binds and uploads the bricks that become resident, unbinds those that no longer are (only the
  // difference), re-derives the block ranges. Call set_lut after to rebuild the maps. `decoded`
  // (optional): texels decoded ahead; bricks found there are not read from the file.
  ResidencyStats update_residency(const std::vector<uint8_t>& resident, const DecodedBricks* decoded = nullptr);
  // The same for the stand-in's bricks (multires() only).
  ResidencyStats update_stand_in(const std::vector<uint8_t>& resident, const DecodedBricks* decoded = nullptr);
  // The level drawn and the stand-in, as residency sees them (bricks, summaries, resident set).
  const LevelResidency& level_residency() const { return fine_; }
  const LevelResidency& stand_in_residency() const { return coarse_; }
  // Reads a resident brick back from its page (the level drawn, or the stand-in): what the
  // shader samples, for checks that pages hold their bricks' bytes.
  std::vector<uint8_t> read_resident_brick(bool stand_in, uint32_t brick) const;
  // Bricks that an update given `decoded` bricks still had to read from the file (I/O on the
  // caller's thread): 0 for a stream whose pumps only apply what its worker decoded.
  uint64_t synchronous_reads() const { return synchronous_reads_.load(); }
  bool sparse() const { return !sparse_images_.empty(); }
  // The direct upload path is used when its start-up probe passes, unless disabled here (tests
  // run both paths) or by SPARSECAST_COPY_UPLOAD=1.
  void allow_direct_upload(bool allow) { allow_direct_upload_ = allow; }
  bool direct_upload() const { return direct_upload_; }
  uint32_t volume_images() const { return sparse() ? uint32_t(sparse_images_.size()) : 1u; }
  const std::vector<uint8_t>& resident_bricks() const { return fine_.resident; }
  uint64_t resident_bytes() const {  // fine and coarse
    uint64_t pages = 0;
    for (const auto& image : sparse_images_) pages += image->resident_pages();
    return sparse() ? pages * sparse_images_[0]->page_bytes() + coarse_resident_bytes() : 0;
  }
  uint64_t page_bytes() const { return sparse() ? sparse_images_[0]->page_bytes() : 0; }
  // Device memory allocated for pages (chunks; >= resident bytes).
  uint64_t pool_bytes() const {
    uint64_t bytes = coarse_image_ ? coarse_image_->pool_bytes() : 0;
    for (const auto& image : sparse_images_) bytes += image->pool_bytes();
    return bytes;
  }

  // Uploads the transfer-function table (4 * kLutSize floats) and rebuilds the maps.
  MapBuildTimes set_lut(const std::vector<float>& lut);

  ImageRGBA render(const ViewRays& rays, const RenderSettings& s);
  // The same into `image`, whose storage is reused (a viewer's frames allocate nothing).
  void render(const ViewRays& rays, const RenderSettings& s, ImageRGBA& image);
  // One warm-up frame, then `frames` frames each timed with GPU timestamps (ms per frame).
  std::vector<double> time_frames(const ViewRays& rays, const RenderSettings& s, unsigned frames);
  // Per-frame counters from the counting variant of the shader (never the timed one).
  FrameCounters count(const ViewRays& rays, const RenderSettings& s);

  // Compiles the ray caster for these settings and a volume of `images` sparse images (with a
  // stand-in or not) on another thread, so that the first frame does not wait for it (the
  // upload runs meanwhile). The next frame takes it.
  void prepare_pipeline(const RenderSettings& s, uint32_t images, bool multires);

  // Measurement only (sweep): render with the ray caster compiled without any effect code, the
  // baseline that shows an unshaded scene does not pay for the shading code's existence.
  void use_build_without_effects(bool on) { without_effect_code_ = on; }

  const BlockGrid& grid() const { return grid_; }
  // Bytes the renderer holds per volume besides the bricks: GPU maps (block ranges 4 B, occupancy,
  // scratch, distance 1 B each, LOD map 1 B, per renderer block) and on the host the summary
  // ranges (4 B per summary block: `summary_block`, the merged size, for the fine level,
  // `coarse_summary_block` for the stand-in) and the LOD map; with `octant_maps` (anisotropic
  // skipping) 8 B more per renderer block; for budgets that must cover everything.
  static uint64_t overhead_bytes(const Dims& dims, unsigned block_size, bool multires, const Dims& coarse_dims,
                                 unsigned summary_block = 4, unsigned coarse_summary_block = 4, bool octant_maps = false);
  // The ray caster's binding table, binding k's type at k (checked against the shaders' own
  // declarations by tests/test_shared_layout.cpp through gpu::reflect_bindings).
  static std::span<const VkDescriptorType> raycast_binding_types();
  // Whether the device filters the images of a volume of this type linearly (Filter::Linear).
  bool filters_linearly(VoxelType type) const;
  // --filter auto: linear where the device filters the type's images, exact otherwise.
  Filter auto_filter(VoxelType type) const { return filters_linearly(type) ? Filter::Linear : Filter::Exact; }
  // Where the skip maps are built (SkipMaps; Auto: the host on a CPU device). Before a volume.
  void set_map_builder(MapBuilder builder);
  bool maps_built_on_host() const { return maps_->builds_on_host(); }
  double octant_build_ms() const { return octant_ms_; }
  // Cell skipping (RenderSettings::cells): a dense volume of an integer type of at most
  // CellMapImage::kMaxVolumeBytes; the cell map is built before the first frame that asks for
  // it after each table (the times of the last build).
  // Before upload_volume: whether the next dense volumes may have a cell map (which keeps a copy
  // of their voxels; off by default, so that callers that never skip cells do not pay for it).
  void allow_cell_skipping(bool allow) { cells_allowed_ = allow; }
  bool cell_skipping_available() const { return cells_->available(); }
  bool cell_map_built() const { return cells_->ready(); }
  CellMapTimes cell_map_times() const { return cell_times_; }
  // Whether frames with these settings skip cells (for CellSkipping::Auto: after the first such
  // frame, which builds the map and its verdict) and the map's visible-cell fraction.
  bool cell_skipping_used(const RenderSettings& s) const { return uses_cells(s, multires()); }
  double visible_cell_fraction() const { return cells_->visible_fraction(); }
  std::vector<uint8_t> read_occupancy() const;  // 0 = occupied, 1 = empty
  std::vector<uint8_t> read_distance() const;

 private:
  void upload_lut(const std::vector<float>& lut);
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
    auto operator<=>(const PipelineKey&) const = default;
  };
  const gpu::ComputePipeline& raycast_pipeline(bool count_samples, const RenderSettings& s);
  PipelineKey pipeline_key(bool count_samples, const RenderSettings& s, uint32_t images, bool multires) const;
  std::unique_ptr<gpu::ComputePipeline> make_pipeline(bool count_samples, const RenderSettings& s, uint32_t images,
                                                      bool multires) const;
  void join_prepared();
  std::thread preparing_;
  PipelineKey prepared_key_{};
  bool column_runs_ = false;  // the last prepared view's column_runs_pay (prepare_skipping)
  std::unique_ptr<gpu::ComputePipeline> prepared_;
  // The ray caster's resources for one dispatch (what is uploaded now), given at record time.
  gpu::Bindings raycast_bindings(EssMode ess, Filter filter) const;
  void ensure_output(unsigned width, unsigned height);
  void record_frame(VkCommandBuffer cmd, const gpu::ComputePipeline& p, const shader::RayCastParams& params,
                    const RenderSettings& s) const;
  void create_maps();  // the skip maps' images for grid_, from block_ranges_
  VkImageView volume_view(uint32_t image = 0) const {
    return sparse() ? sparse_images_[std::min<size_t>(image, sparse_images_.size() - 1)]->view() : volume_->view();
  }
  shader::RayCastParams params_for(const ViewRays& rays, const RenderSettings& s) const;
  // Anisotropic skipping: the octant maps that the view's rays use (view_octants), built the
  // first time a frame asks for them.
  void prepare_skipping(const ViewRays& rays, const RenderSettings& s);
  static uint32_t raycast_storage_images();  // storage images the ray caster binds
  // Coarse texel per fine texel of the stand-in: 2^-(levels between them).
  double coarse_scale() const { return 1.0 / double(1u << (coarse_.level - fine_.level)); }

  gpu::Context& context_;
  VolumeInfo info_{};
  ValueMapping mapping_{};
  BlockGrid grid_{};
  std::vector<uint32_t> block_ranges_;
  std::unique_ptr<gpu::Image> volume_;
  // Sparse path: the image, the file it streams from, its bricks and their residency.
  std::vector<std::unique_ptr<gpu::SparseImage>> sparse_images_;  // along z (split_)
  VolumeSplit split_{};
  // Multi-resolution stand-in: the coarse level's image, bricks, summaries, and the LOD map.
  std::unique_ptr<gpu::SparseImage> coarse_image_;
  LevelResidency coarse_;
  std::vector<uint8_t> lod_;
  std::unique_ptr<gpu::Image> lod_image_;
  void apply_multires_ranges();  // block_ranges_ + lod_ from both levels; uploads the LOD map
  // Where a brick's voxels go: an image, a page of it, and how many slices (0: the whole brick;
  // 1: the overlap slice that the image below a split keeps).
  struct Placement {
    uint32_t image;
    gpu::SparseImage::Page page;
    uint32_t slices;
  };
  struct BrickUpload {
    uint64_t bytes_uploaded = 0;
    std::vector<uint32_t> failed;  // bricks that could not be read
    std::string first_error;
  };
  BrickUpload upload_bricks(uint32_t level, const BrickGrid& grid, const std::vector<uint32_t>& list,
                            const std::function<std::vector<Placement>(uint32_t)>& placements,
                            const std::vector<gpu::SparseImage*>& images, const DecodedBricks* decoded = nullptr);
  BrickUpload upload_coarse_bricks(const std::vector<uint32_t>& bricks, const DecodedBricks* decoded = nullptr);
  std::vector<Placement> fine_placements(uint32_t brick) const;
  bool allow_direct_upload_ = true, direct_upload_ = false, release_host_pages_ = false;
  const ScvReader* reader_ = nullptr;
  LevelResidency fine_;  // the level drawn (its bricks, summaries and resident set)
  std::unique_ptr<SkipMaps> maps_;
  std::unique_ptr<CellMapImage> cells_;
  // The linear filter's cell margin's device part (raycast_common.glsl cellVisible): 2^-subTexelPrecisionBits.
  float cell_margin_ = 0;
  bool cells_allowed_ = false;
  bool may_use_cells(const RenderSettings& s, bool multires) const {
    return s.cells != CellSkipping::Off && s.ess != EssMode::None && !multires && grid_.block == 4 &&
           cells_->available();
  }
  // Only with a built map: until then the binding holds a stand-in that would skip everything.
  bool uses_cells(const RenderSettings& s, bool multires) const {
    return may_use_cells(s, multires) && cells_->ready() && (s.cells == CellSkipping::On || cells_->pays());
  }
  CellMapTimes cell_times_;  // the last build of the cell map
  double octant_ms_ = 0;  // the last build of the octant maps (before a frame that needed them)  // occupancy and distance maps and their passes
  std::unique_ptr<gpu::Image> lut_;  // the table the ray caster reads (kLutSize x 1, RGBA32F)
  std::unique_ptr<gpu::Buffer> counters_;
  std::unique_ptr<gpu::Buffer> effects_, lut2d_;
  bool without_effect_code_ = false;
  uint32_t sparse_apron_ = 1;
  std::vector<uint32_t> residency_prefix_;
  uint64_t uncovered_blocks_ = 0;
  std::atomic<uint64_t> synchronous_reads_{0};
  void count_uncovered();  // from block_ranges_, before they go to the GPU
  std::unique_ptr<gpu::Image> output_;
  std::unique_ptr<gpu::Buffer> readback_;
  VkSampler sampler_ = VK_NULL_HANDLE;         // nearest (the device map builder's occupancy pass)
  VkSampler linear_sampler_ = VK_NULL_HANDLE;  // Filter::Linear's reads of the volume
  std::map<PipelineKey, std::unique_ptr<gpu::ComputePipeline>> pipelines_;
};

}  // namespace sparsecast
