#pragma once
// The streaming engine's policy (issue 12), in one place: which pyramid level is drawn, at which
// block size, which coarser level stands in where its bricks are left out, and how the budget is
// split between maps, the stand-in and the fine bricks. CPU only: VolumeRenderer binds and
// uploads what the plan says; the scene layer (scene/scene_renderer) only asks.
//
// The rule: the image is always complete. When the budget does not hold every needed brick of
// the level drawn, some coarser level (any, not only the next) stands in with every brick that a
// substituted block could read, so every visible occupied region is drawn at some level; the
// rest of the budget refines, nearest (largest projected voxel, see plan_residency) first. A
// budget too small even for the coarsest complete image is refused with the smallest that works.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/render_settings.hpp"
#include "gpu/context.hpp"
#include "maps/residency.hpp"
#include "core/transfer_function.hpp"
#include "io/scv_reader.hpp"
#include "stream/sparse_volume.hpp"

namespace sparsecast {

// Renderer block size chosen when none is given: the smallest of 4, 8, 16 whose maps and block
// ranges take at most this share of the budget (skipping is exact at any block size).
inline constexpr double kMetadataShare = 0.05;
// The finest coarser level whose stand-in reserve takes at most this share of the brick budget
// stands in; if none does, the finest whose reserve fits at all.
// The stand-in is the safety net that makes every image complete; refinement spends the rest, so
// a small share: on the 2048 x 2048 x 2612 heart at 4 GiB level 2 (130 MiB, ~2,000 bricks, read
// in a fraction of a second) rather than level 1 (1 GiB).
inline constexpr double kStandInShare = 0.125;

// Block summaries merged per (level, block size), kept between plans: they depend on the file and
// the value mapping, not on the view or the table, so a re-plan reads nothing from the file.
class SummaryCache {
 public:
  const std::vector<uint32_t>& get(const ScvReader& reader, uint32_t level, const ValueMapping& mapping,
                                   unsigned block);
  uint64_t bytes() const;
  // Drops every entry but these (level, block size) pairs: what the chosen plan uses.
  void keep_only(const std::vector<std::pair<uint32_t, unsigned>>& keys);

 private:
  std::map<std::pair<uint32_t, unsigned>, std::vector<uint32_t>> ranges_;
};

// The budget of a streamed volume, in one place: `asked` (0: the default, half the largest
// device-local heap, which lavapipe reports as host memory), lowered on lavapipe to the pages that
// the process's memory mappings allow (gpu::Context::max_sparse_pages; counted as if the whole
// budget were pages of `page_bytes`), saying so on stderr.
// `note` (empty unless lowered) says so: the caller prints it only where the lowered budget
// changes what is resident (stream_budget_note), not for a volume that fits it whole.
struct StreamBudget {
  uint64_t bytes = 0;
  std::string note;
};
StreamBudget stream_budget(uint64_t asked, const gpu::Context& context, uint64_t page_bytes);

struct StreamRequest {
  uint64_t budget_bytes = 0;         // everything resident: bricks, maps, block ranges
  uint64_t image_limit = 0;          // bytes per sparse image
  uint32_t max_image_dimension = 0;  // maxImageDimension3D
  uint32_t max_images = 1;           // sparse images the shader binds along z
  unsigned block = 0;                // renderer block size; 0: chosen by kMetadataShare
  uint32_t apron = 1;                // Effects::apron_voxels
  ValueMapping mapping;
  std::vector<uint32_t> prefix;      // the table's opacity prefix (opacity_prefix); channels: one each
  // The file's channels drawn (issue 28); more than one are planned together (plan_channels:
  // one level, no stand-in). Empty: channel 0 alone.
  std::vector<uint32_t> channels;
  Camera camera;
  Vec3 spacing{1, 1, 1};             // level 0's
  unsigned width = 1, height = 1;
  bool progressive = false;          // frames start from the stand-in alone: keep its whole reserve
  uint64_t host_reserve_bytes = 0;   // held besides bricks and maps (the stream's decoded backlog)
  SummaryCache* cache = nullptr;     // optional: summaries kept between plans (same file and mapping)
  const RenderSettings* frames = nullptr;  // optional: the frames' settings, to compile the ray caster early
  // The stand-in bricks of the table drawn now (level hold_level), kept in the reserve while a new
  // table's stand-in streams in, so that frames stay complete under the old table until then.
  uint32_t hold_level = ~0u;
  std::vector<uint8_t> hold_bricks;
};

struct StreamPlan {
  uint32_t level = 0;                // the level drawn
  unsigned block = 4;                // the renderer's block size
  VolumeSplit split;                 // of the level drawn into sparse images
  BrickGrid bricks;
  ViewRays rays;                     // the view in the level's texel space
  LevelSummaries summaries;          // the level's, merged at `block`
  ResidencyPlan plan;                // the level's bricks
  std::optional<CoarseStandIn> stand_in;
  uint64_t coarse_bricks = 0, coarse_bytes = 0, blocks_substituted = 0;
  bool holds = false;                // the stand-in's bricks include the request's hold_bricks
  std::vector<uint8_t> stand_in_own; // with a stand-in: its bricks that this table needs (no hold)
  uint64_t overhead_bytes = 0;       // maps and block ranges, counted in the budget
  uint64_t page_bytes = 0;
  std::string note;                  // what was chosen and why, one line
};

// The prefixes a stream plans by: skip_prefix of each drawn channel's table in `lut` (one table of
// 4 * kLutSize floats per channel, one after another), concatenated.
std::vector<uint32_t> stream_prefix(const std::vector<float>& lut, SkipRule rule, uint32_t channels);

// Several channels (request.channels > 1, issue 28): residency per channel over one brick grid.
// Channel c needs the bricks its own table and summaries need (needed_bricks); each spatial brick
// is planned once with page cost = the channels that need it (nearest first, as plan_residency),
// and when kept every channel that needs it gets its page (brick slot c N + b, LevelResidency):
// a channel that needs none (hidden, transparent there, or empty) takes no budget. All channels
// are drawn from one level, stacked along z in one image (no split, no stand-in): a budget that
// does not hold every needed page of a level draws the next coarser one whole.
// Throws Error when no level fits the device's images, or when the budget holds no complete image
// (the message names the smallest budget that does).
StreamPlan plan_stream(const ScvReader& reader, const StreamRequest& request);

}  // namespace sparsecast
