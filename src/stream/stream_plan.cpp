#include "stream/stream_plan.hpp"

#include <cstdio>
#include <algorithm>
#include <limits>

#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "shared_types.h"

namespace sparsecast {
namespace {

// Rounded up: a budget named as enough must be enough.
std::string mib(uint64_t bytes) {
  if (bytes < (16u << 20)) return std::to_string((bytes + 1023) >> 10) + " KiB";
  return std::to_string((bytes + (1u << 20) - 1) >> 20) + " MiB";
}

// Summary blocks for a stand-in k levels coarser than blocks of `block`: the same world size
// (block / 2^k), at least the file's own (merging never goes below it).
unsigned coarse_summary_block(unsigned block, uint32_t k, unsigned file_block) {
  const unsigned b = std::max<unsigned>(file_block, k < 8 ? block >> k : 0);
  return b % file_block ? file_block : b;
}

struct Attempt {
  std::optional<StreamPlan> plan;
  uint64_t smallest = std::numeric_limits<uint64_t>::max();  // the least budget this level and block need
};

// What every attempt at `level` and `block` starts from: the level, block size, split, page size
// (one brick of one channel) and the level's brick grid.
StreamPlan plan_head(const ScvReader& reader, uint32_t level, unsigned block, const VolumeSplit& split) {
  const auto& h = reader.header();
  StreamPlan p;
  p.level = level;
  p.block = block;
  p.split = split;
  p.page_bytes = uint64_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
  p.bricks = make_brick_grid(reader.levels()[level].dims, h.brick);
  return p;
}

// One level drawn at one block size: the fine plan and, when bricks are left out or frames start
// coarse, the stand-in.
Attempt try_level(const ScvReader& reader, const StreamRequest& r, uint32_t level, unsigned block,
                  const VolumeSplit& split) {
  Attempt out;
  const auto& h = reader.header();
  const auto& levels = reader.levels();
  StreamPlan p = plan_head(reader, level, block, split);
  const uint64_t page = p.page_bytes;
  const Dims d = levels[level].dims;
  const BlockGrid grid = make_block_grid(d, block);
  const std::vector<uint8_t> page_cost = split_page_cost(p.bricks, split);
  // A cache keeps a second copy of the summaries the renderer holds (so re-plans read nothing).
  const uint64_t cached = r.cache ? grid.block_count() * sizeof(uint32_t) : 0;
  const bool octants = r.frames && r.frames->ess == EssMode::Anisotropic;
  const uint64_t overhead = sparse_overhead_bytes(d, block, false, d, block, 4, octants) + r.host_reserve_bytes + cached;
  // The bricks the transfer function needs, from the block summaries merged at the renderer's
  // block size (at B = 4 exactly the file's; larger blocks need a superset, never fewer).
  p.summaries = {grid, r.cache ? r.cache->get(reader, level, r.mapping, block)
                               : reader.read_block_ranges(level, r.mapping, block)};
  const std::vector<uint8_t> needed = needed_bricks(occupancy_map(p.summaries.ranges, r.prefix), grid, p.bricks, r.apron);
  uint64_t pages_needed = 0;
  for (size_t i = 0; i < needed.size(); ++i) pages_needed += needed[i] ? page_cost[i] : 0;
  out.smallest = overhead + pages_needed * page;  // everything of this level
  // The view in this level's texel space (a level-l voxel is 2^l voxels of level 0): the frames'
  // rays and, for the plan, bricks in the frustum first, nearest to the eye first.
  p.rays = make_view_rays(r.camera, r.spacing * double(1u << level), r.width, r.height);
  if (overhead >= r.budget_bytes) return out;
  p.plan = plan_residency(needed, p.bricks, page, r.budget_bytes - overhead, p.rays.eye, &page_cost, &p.rays);
  p.overhead_bytes = overhead;
  std::string stand_in_note;
  if (p.plan.bricks_missing || r.progressive) {
    // Any coarser level may stand in: the finest whose reserve takes at most kStandInShare of
    // the brick budget, else the finest whose reserve fits at all. The reserve (every coarse
    // brick that a block occupied at this level could read) depends neither on the budget nor
    // on the coarse summaries: candidates are weighed by it, and only the one chosen reads its
    // summaries and is planned.
    struct Candidate {
      uint32_t level = 0;
      unsigned block = 0;
      uint64_t overhead = 0, reserve_bricks = 0;
      std::vector<uint8_t> reserve;
    };
    std::optional<Candidate> chosen, fallback;
    for (uint32_t c = level + 1; c < levels.size(); ++c) {
      const uint32_t k = c - level;
      const BrickGrid cbricks = make_brick_grid(levels[c].dims, h.brick);
      const VolumeSplit csplit = plan_split(cbricks, page, r.image_limit, r.max_image_dimension, 1);
      if (!csplit.possible || csplit.slab_depth != 0) continue;  // the stand-in is one image
      Candidate cand;
      cand.level = c;
      cand.block = coarse_summary_block(block, k, h.block_size);
      cand.overhead =
          sparse_overhead_bytes(d, block, true, levels[c].dims, block, cand.block, octants) + r.host_reserve_bytes +
          (r.cache ? (grid.block_count() + make_block_grid(levels[c].dims, cand.block).block_count()) * sizeof(uint32_t) : 0);
      cand.reserve = coarse_reserve(p.summaries.ranges, r.prefix, grid, cbricks, 1.0 / double(1u << k), SampleApron{r.apron});
      for (uint8_t x : cand.reserve) cand.reserve_bricks += x;
      const uint64_t reserve_bytes = cand.reserve_bricks * page;
      out.smallest = std::min(out.smallest, cand.overhead + reserve_bytes);
      const uint64_t brick_budget = r.budget_bytes > cand.overhead ? r.budget_bytes - cand.overhead : 0;
      if (cand.overhead >= r.budget_bytes || reserve_bytes > brick_budget) continue;
      if (double(reserve_bytes) <= kStandInShare * double(brick_budget)) {
        chosen = std::move(cand);
        break;
      }
      if (!fallback) fallback = std::move(cand);
    }
    if (!chosen) chosen = std::move(fallback);
    if (chosen) {
      const uint32_t c = chosen->level;
      const BrickGrid cbricks = make_brick_grid(levels[c].dims, h.brick);
      LevelSummaries csum{make_block_grid(levels[c].dims, chosen->block),
                          r.cache ? r.cache->get(reader, c, r.mapping, chosen->block)
                                  : reader.read_block_ranges(c, r.mapping, chosen->block)};
      const uint64_t brick_budget = r.budget_bytes - chosen->overhead;
      // A table change: the old table's stand-in bricks stay reserved beside the new ones, if both
      // fit (otherwise the new table is drawn as soon as it is set, with blocks missing until its
      // stand-in arrives).
      p.stand_in_own = chosen->reserve;
      if (c == r.hold_level && r.hold_bricks.size() == chosen->reserve.size()) {
        std::vector<uint8_t> both = chosen->reserve;
        uint64_t n = 0;
        for (size_t i = 0; i < both.size(); ++i) n += (both[i] |= r.hold_bricks[i]);
        if (n * page <= brick_budget) {
          chosen->reserve = std::move(both);
          chosen->reserve_bricks = n;
          p.holds = true;
        }
      }
      MultiResolution mr = plan_multires(needed, p.bricks, page_cost, grid, csum.ranges, csum.grid, cbricks,
                                         1.0 / double(1u << (c - level)), r.prefix, page, brick_budget, p.rays.eye,
                                         &p.rays, SampleApron{r.apron}, &p.summaries.ranges, &chosen->reserve);
      p.plan = mr.fine;
      p.overhead_bytes = chosen->overhead;
      p.coarse_bricks = r.progressive ? chosen->reserve_bricks : mr.coarse_bricks;
      p.coarse_bytes = p.coarse_bricks * page;
      p.blocks_substituted = mr.blocks_substituted;
      p.stand_in = CoarseStandIn{c, r.progressive ? std::move(mr.coarse_reserve) : std::move(mr.coarse_resident),
                                                 std::move(csum)};
      stand_in_note = "; level " + std::to_string(c) + " stands in (" + std::to_string(p.coarse_bricks) +
                      " coarse bricks, " + mib(p.coarse_bytes) + ", " + std::to_string(p.blocks_substituted) +
                      " blocks drawn coarser)";
    } else if (p.plan.bricks_missing) {
      return out;  // no complete image at this level and block size
    }
    // Progressive with every brick fitting and no level to stand in: frames fill in as bricks
    // arrive (a one-level file).
  }
  p.plan.budget_bytes = r.budget_bytes;
  p.note = stand_in_note;
  out.plan = std::move(p);
  return out;
}

// Several channels at one level and block size: residency per channel, planned per spatial brick
// (see stream_plan.hpp); complete or nothing.
Attempt try_channels(const ScvReader& reader, const StreamRequest& r, uint32_t level, unsigned block,
                     const VolumeSplit& split) {
  Attempt out;
  const auto channels = uint32_t(r.channels.size());
  const size_t table = shader::kLutSize + 1;
  if (r.prefix.size() != table * channels) throw Error("internal error: one prefix per streamed channel");
  StreamPlan p = plan_head(reader, level, block, split);
  const uint64_t page = p.page_bytes;
  const Dims d = reader.levels()[level].dims;
  const BlockGrid grid = make_block_grid(d, block);
  const size_t n = p.bricks.brick_count();
  const bool octants = r.frames && r.frames->ess == EssMode::Anisotropic;
  // One channel's maps and ranges (sparse_overhead_bytes), and per further channel its block ranges
  // on the device and the host's summaries (4 B each per block), plus the channel masks (1 B).
  const uint64_t overhead = sparse_overhead_bytes(d, block, false, d, block, 4, octants) + r.host_reserve_bytes +
                            (channels - 1) * grid.block_count() * 8 + grid.block_count();
  p.summaries.grid = grid;
  std::vector<uint8_t> needed(n, 0), cost(n, 0);
  std::vector<std::vector<uint8_t>> own(channels);
  for (uint32_t c = 0; c < channels; ++c) {
    const std::vector<uint32_t> ranges = reader.read_block_ranges(level, r.mapping, block, r.channels[c]);
    const std::vector<uint32_t> prefix(r.prefix.begin() + c * table, r.prefix.begin() + (c + 1) * table);
    own[c] = needed_bricks(occupancy_map(ranges, prefix), grid, p.bricks, r.apron);
    for (size_t i = 0; i < n; ++i) needed[i] |= own[c][i], cost[i] += own[c][i];
    p.summaries.ranges.insert(p.summaries.ranges.end(), ranges.begin(), ranges.end());
  }
  uint64_t pages_needed = 0;
  for (uint8_t x : cost) pages_needed += x;
  out.smallest = overhead + pages_needed * page;
  p.rays = make_view_rays(r.camera, r.spacing * double(1u << level), r.width, r.height);
  if (overhead >= r.budget_bytes) return out;
  const ResidencyPlan spatial = plan_residency(needed, p.bricks, page, r.budget_bytes - overhead, p.rays.eye, &cost, &p.rays);
  if (spatial.bricks_missing) return out;  // no stand-in for several channels: a coarser level, whole
  // Per channel slot: needed where that channel needs the brick, resident where it is kept too;
  // the order: each kept brick's channels together, nearest brick first.
  ResidencyPlan& plan = p.plan;
  plan.needed.assign(n * channels, 0);
  plan.resident.assign(n * channels, 0);
  for (uint32_t c = 0; c < channels; ++c)
    for (size_t i = 0; i < n; ++i) {
      plan.needed[c * n + i] = own[c][i];
      plan.resident[c * n + i] = own[c][i] && spatial.resident[i];
    }
  for (uint32_t i : spatial.order)
    for (uint32_t c = 0; c < channels; ++c)
      if (own[c][i]) plan.order.push_back(uint32_t(c * n + i));
  plan.bricks_needed = pages_needed;
  plan.bricks_resident = plan.order.size();
  plan.bytes_resident = plan.bricks_resident * page;
  plan.budget_bytes = r.budget_bytes;
  p.overhead_bytes = overhead;
  out.plan = std::move(p);
  return out;
}

}  // namespace

std::vector<uint32_t> stream_prefix(const std::vector<float>& lut, SkipRule rule, uint32_t channels) {
  if (channels <= 1) return skip_prefix(lut, rule);
  const size_t table = 4 * size_t(shader::kLutSize);
  if (lut.size() != table * channels) throw Error("internal error: one table per streamed channel");
  std::vector<uint32_t> out;
  for (uint32_t c = 0; c < channels; ++c) {
    const std::vector<uint32_t> prefix =
        skip_prefix(std::vector<float>(lut.begin() + c * table, lut.begin() + (c + 1) * table), rule);
    out.insert(out.end(), prefix.begin(), prefix.end());
  }
  return out;
}

const std::vector<uint32_t>& SummaryCache::get(const ScvReader& reader, uint32_t level, const ValueMapping& mapping,
                                               unsigned block) {
  auto it = ranges_.find({level, block});
  if (it == ranges_.end()) it = ranges_.emplace(std::pair{level, block}, reader.read_block_ranges(level, mapping, block)).first;
  return it->second;
}

void SummaryCache::keep_only(const std::vector<std::pair<uint32_t, unsigned>>& keys) {
  std::erase_if(ranges_, [&](const auto& e) { return std::find(keys.begin(), keys.end(), e.first) == keys.end(); });
}

uint64_t SummaryCache::bytes() const {
  uint64_t n = 0;
  for (const auto& [key, r] : ranges_) n += r.size() * sizeof(uint32_t);
  return n;
}

StreamPlan plan_stream(const ScvReader& reader, const StreamRequest& r) {
  const auto& h = reader.header();
  const auto& levels = reader.levels();
  const uint64_t page = uint64_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
  // Channels planned per channel: several, or one that is not channel 0 (try_level plans channel 0).
  const bool several = r.channels.size() > 1 || (r.channels.size() == 1 && r.channels[0] != 0);
  // How a level is split: several channels stack in one image (whole bricks per channel, see
  // ResidentLevel), which must hold them all.
  const auto split_of = [&](const Dims& d) {
    BrickGrid g = make_brick_grid(d, h.brick);
    if (!several) return plan_split(g, page, r.image_limit, r.max_image_dimension, r.max_images);
    const uint64_t depth = uint64_t(g.count[2]) * h.brick[2] * r.channels.size();
    if (depth > r.max_image_dimension) {
      VolumeSplit none;
      none.why_not = std::to_string(r.channels.size()) + " channels stacked are " + std::to_string(depth) +
                     " slices, over the device's " + std::to_string(r.max_image_dimension);
      return none;
    }
    g = make_brick_grid({d[0], d[1], uint32_t(depth)}, h.brick);
    return plan_split(g, page, r.image_limit, r.max_image_dimension, 1);
  };
  // The finest level that one sparse image, or up to max_images along z, can hold.
  std::string why;
  uint32_t first = 0;
  VolumeSplit split;
  for (; first < levels.size(); ++first) {
    split = split_of(levels[first].dims);
    if (split.possible) break;
    why += "level " + std::to_string(first) + " (" + format_dims(levels[first].dims) + ") does not fit: " + split.why_not + "; ";
  }
  if (first == levels.size())
    throw Error("no level of the brick file fits the device's sparse images: " + why.substr(0, why.size() - 2));
  uint64_t smallest = std::numeric_limits<uint64_t>::max();
  for (uint32_t level = first; level < levels.size(); ++level) {
    const Dims d = levels[level].dims;
    const VolumeSplit s = level == first ? split : split_of(d);
    if (!s.possible) continue;
    // Block sizes to try: the one given, or the smallest whose maps take at most kMetadataShare
    // of the budget, then (if that leaves no complete image) 16, whose maps are the smallest.
    std::vector<unsigned> blocks;
    if (r.block) {
      blocks = {r.block};
    } else {
      const Dims cd = level + 1 < levels.size() ? levels[level + 1].dims : d;
      unsigned chosen = 16;
      for (unsigned b : {4u, 8u, 16u})
        if (double(sparse_overhead_bytes(d, b, true, cd, b, coarse_summary_block(b, 1, h.block_size),
                                                  r.frames && r.frames->ess == EssMode::Anisotropic)) <=
            kMetadataShare * double(r.budget_bytes)) {
          chosen = b;
          break;
        }
      blocks = chosen == 16 ? std::vector<unsigned>{16} : std::vector<unsigned>{chosen, 16};
    }
    for (unsigned block : blocks) {
      Attempt a = several ? try_channels(reader, r, level, block, s) : try_level(reader, r, level, block, s);
      smallest = std::min(smallest, a.smallest);
      if (!a.plan) continue;
      StreamPlan& p = *a.plan;
      const std::string split_note =
          s.slab_depth ? ", split into " + std::to_string(s.images) + " images of " + std::to_string(s.slab_depth) +
                             " slices + 1 overlap (per-image limit " + mib(r.image_limit) + ")"
                       : ", one image";
      std::string because = why.empty() ? "" : ", because " + why.substr(0, why.size() - 2);
      if (level > first) because += ", because level " + std::to_string(first) + " holds no complete image in the budget";
      const std::string channel_note = several ? ", " + std::to_string(r.channels.size()) + " channels stacked" : "";
      p.note = "sparse residency: level " + std::to_string(level) + " (" + format_dims(d) + ")" + because + split_note +
               channel_note +
               ", blocks of " + std::to_string(block) + "; " + std::to_string(p.plan.bricks_resident) + " of " +
               std::to_string(p.plan.needed.size()) + (several ? " channel bricks" : " bricks") + " resident (" + std::to_string(p.plan.bricks_needed) +
               " needed), " + mib(p.plan.bytes_resident) + " of " + mib(r.budget_bytes) + " budget (" +
               mib(p.overhead_bytes) + " of it for maps and block ranges)" +
               (p.plan.bricks_missing ? "; " + std::to_string(p.plan.bricks_missing) +
                                            " needed bricks over budget (nearest kept)"
                                      : std::string()) +
               p.note;
      return std::move(p);
    }
  }
  throw Error("--budget " + mib(r.budget_bytes) + " holds no complete image of this volume under this transfer "
              "function: at least " + mib(smallest) + " is needed (the coarsest level that stands in, with its maps)");
}

namespace {
// The largest device-local heap: lavapipe reports host memory here.
uint64_t device_heap_bytes(const gpu::Context& context) {
  VkPhysicalDeviceMemoryProperties props;
  vkGetPhysicalDeviceMemoryProperties(context.physical_device(), &props);
  uint64_t best = 0;
  for (uint32_t i = 0; i < props.memoryHeapCount; ++i)
    if (props.memoryHeaps[i].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT) best = std::max<uint64_t>(best, props.memoryHeaps[i].size);
  return best;
}


}  // namespace

StreamBudget stream_budget(uint64_t asked, const gpu::Context& context, uint64_t page_bytes) {
  StreamBudget b{asked ? asked : device_heap_bytes(context) / 2, {}};
  const uint64_t max_pages = context.max_sparse_pages();
  if (max_pages != UINT64_MAX && b.bytes / page_bytes > max_pages) {
    b.bytes = max_pages * page_bytes;
    b.note = "note: budget lowered to " + std::to_string(b.bytes >> 20) +
             " MiB: lavapipe maps resident pages into the process (a run of neighbouring ones as one) and "
             "vm.max_map_count allows about " + std::to_string(max_pages) +
             " pages here in runs of 4 (sysctl -w vm.max_map_count=262144 raises it)";
  }
  return b;
}

}  // namespace sparsecast
