// SparseVolume (sparse_volume.hpp): residency bookkeeping over the renderer's ResidentLevel
// images, moved here from the render room so that render/ binds and writes what it is handed.
#include "stream/sparse_volume.hpp"

#include <algorithm>
#include <chrono>

#include "util/error.hpp"

namespace sparsecast {
namespace {

using Clock = std::chrono::steady_clock;
double ms_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

}  // namespace

DecodedBrick decode_brick(const ScvReader& reader, uint32_t level, uint32_t brick) {
  DecodedBrick out;
  const BrickGrid g = make_brick_grid(reader.levels().at(level).dims, reader.header().brick);
  const auto [bx, by, bz] = g.coords(brick);
  try {
    out.texels = reader.read_brick(level, bx, by, bz);
  } catch (const Error& e) {
    out.error = e.what();
    return out;
  }
  prepare_image_texels(reader.header().type, out.texels, reader.header().value_min, reader.header().value_max);
  return out;
}

DecodedBrick decode_brick(const ScvReader& reader, uint32_t level, uint32_t slot, const std::vector<uint32_t>& channels) {
  if (channels.size() <= 1 && (channels.empty() || channels[0] == 0)) return decode_brick(reader, level, slot);
  DecodedBrick out;
  const BrickGrid g = make_brick_grid(reader.levels().at(level).dims, reader.header().brick);
  const uint32_t channel = channels.at(slot / g.brick_count());
  const auto [bx, by, bz] = g.coords(slot % g.brick_count());
  try {
    out.texels = reader.read_brick(level, bx, by, bz, channel);
  } catch (const Error& e) {
    out.error = e.what();
    return out;
  }
  const auto [lo, hi] = reader.channel_range(channel);
  prepare_image_texels(reader.header().type, out.texels, lo, hi);
  return out;
}

uint64_t sparse_overhead_bytes(const Dims& dims, unsigned block_size, bool multires, const Dims& coarse_dims,
                               unsigned summary_block, unsigned coarse_summary_block, bool octant_maps) {
  const uint64_t blocks = make_block_grid(dims, block_size).block_count();
  const uint64_t summaries = make_block_grid(dims, summary_block).block_count();
  uint64_t bytes = blocks * (4 + 3) + summaries * 4;
  if (octant_maps) bytes += blocks * 8;
  if (multires) bytes += blocks * 2 + make_block_grid(coarse_dims, coarse_summary_block).block_count() * 4;
  return bytes;
}

ResidencyStats SparseVolume::upload(uint32_t level, const ValueMapping& mapping, unsigned block_size,
                                    const std::vector<uint8_t>& resident, const VolumeSplit& split,
                                    const CoarseStandIn* coarse, LevelSummaries summaries) {
  const auto& h = reader_.header();
  const Dims dims = reader_.levels().at(level).dims;
  if (coarse && (coarse->level <= level || coarse->level >= reader_.levels().size()))
    throw Error("internal error: the coarse stand-in must be a coarser level of the file");
  SparseLevels shape;
  shape.info.dims = dims;
  shape.info.type = h.type;
  shape.info.spacing = h.spacing * double(1u << level);
  shape.mapping = mapping;
  shape.block_size = block_size;
  shape.apron = apron_;
  shape.channels = drawn_channels();
  if (shape.channels > 1 && coarse) throw Error("internal error: several streamed channels have no stand-in");
  shape.levels.push_back({level, make_brick_grid(dims, h.brick), split});
  if (coarse) shape.levels.push_back({coarse->level, make_brick_grid(reader_.levels()[coarse->level].dims, h.brick)});
  levels_.clear();
  lod_.clear();
  uncovered_blocks_ = 0;
  renderer_.set_sparse_levels(shape);

  auto summaries_of = [&](uint32_t lv, LevelSummaries given, const Dims& d) {
    if (!given.ranges.empty()) return given;
    if (channels_.size() <= 1 && (channels_.empty() || channels_[0] == 0))
      return LevelSummaries{make_block_grid(d, h.block_size), reader_.read_block_ranges(lv, mapping)};
    LevelSummaries all{make_block_grid(d, h.block_size), {}};  // each drawn channel's, one after another
    for (uint32_t c : channels_) {
      const std::vector<uint32_t> r = reader_.read_block_ranges(lv, mapping, h.block_size, c);
      all.ranges.insert(all.ranges.end(), r.begin(), r.end());
    }
    return all;
  };
  LevelResidency fine;
  fine.level = level;
  fine.bricks = shape.levels[0].bricks;
  LevelSummaries s0 = summaries_of(level, std::move(summaries), dims);
  fine.summary_grid = s0.grid;
  fine.summary_ranges = std::move(s0.ranges);
  fine.channels = shape.channels;
  // Merged summaries may be no coarser than the renderer's blocks: a block's range is the merge
  // of the summary blocks that start in it.
  const BlockGrid& grid = renderer_.grid();
  if (fine.summary_ranges.size() != fine.summary_grid.block_count() * fine.channels || fine.summary_grid.volume != dims ||
      fine.summary_grid.block > grid.block || grid.block % fine.summary_grid.block)
    throw Error("internal error: block summaries of the wrong size");
  fine.resident.assign(fine.slots(), 0);
  levels_.push_back(std::move(fine));

  // The stand-in first: update(0) then derives the block ranges once, for both levels.
  ResidencyStats stats;
  if (coarse) {
    const auto t0 = Clock::now();
    LevelResidency c;
    c.level = coarse->level;
    c.bricks = shape.levels[1].bricks;
    if (coarse->resident.size() != c.bricks.brick_count()) throw Error("internal error: coarse mask size");
    LevelSummaries s1 = summaries_of(c.level, coarse->summaries, c.bricks.dims);
    c.summary_grid = s1.grid;
    c.summary_ranges = std::move(s1.ranges);
    if (c.summary_ranges.size() != c.summary_grid.block_count() || c.summary_grid.volume != c.bricks.dims)
      throw Error("internal error: coarse block summaries of the wrong size");
    c.resident.assign(c.bricks.brick_count(), 0);
    levels_.push_back(std::move(c));
    const ResidencyStats c_stats = update_level(1, coarse->resident, nullptr);
    stats.bricks_bound = c_stats.bricks_bound;
    stats.bricks_failed = stats.coarse_bricks_failed = c_stats.bricks_failed;
    stats.bytes_uploaded = c_stats.bytes_uploaded;
    stats.first_error = c_stats.first_error;
    stats.upload_ms = ms_between(t0, Clock::now());  // the stand-in's start counts as upload
  }
  stats.add(update(0, resident));
  return stats;
}

SparseVolume::Written SparseVolume::write_bricks(size_t k, const std::vector<uint32_t>& list,
                                                 const DecodedBricks* decoded) {
  Written result;
  const uint32_t level = levels_[k].level;
  std::vector<std::string> errors(list.size());
  // Each brick is read and decompressed (where the worker did not decode it ahead) by the same
  // parallel task that writes it, while its texels are in cache.
  result.bytes = renderer_.level(k).write(list, [&](size_t j, std::vector<uint8_t>& scratch) -> const std::vector<uint8_t>* {
    const uint32_t i = list[j];
    if (decoded) {
      const auto ahead = decoded->find(brick_key(level, i));
      if (ahead != decoded->end()) {
        if (!ahead->second.error.empty()) return errors[j] = ahead->second.error, nullptr;
        return &ahead->second.texels;
      }
      ++synchronous_reads_;  // a stream's pump should never get here
    }
    DecodedBrick b = decode_brick(reader_, level, i, channels_);
    if (!b.error.empty()) return errors[j] = std::move(b.error), nullptr;
    scratch = std::move(b.texels);
    return &scratch;
  });
  for (size_t j = 0; j < list.size(); ++j)
    if (!errors[j].empty()) {
      result.failed.push_back(list[j]);
      if (result.first_error.empty()) result.first_error = errors[j];
    }
  return result;
}

ResidencyStats SparseVolume::update(size_t k, const std::vector<uint8_t>& resident, const DecodedBricks* decoded) {
  ResidencyStats stats = update_level(k, resident, decoded);
  derive_ranges();
  return stats;
}

ResidencyStats SparseVolume::update_level(size_t k, const std::vector<uint8_t>& resident, const DecodedBricks* decoded) {
  if (k >= levels_.size()) throw Error("internal error: no such resident level");
  LevelResidency& lv = levels_[k];
  if (resident.size() != lv.slots()) throw Error("internal error: residency mask has the wrong size");
  ResidencyStats stats;
  const ResidencyChange change = residency_change(lv.resident, resident);
  const auto t0 = Clock::now();
  ResidentLevel& images = renderer_.level(k);
  images.unbind(change.unbind);
  // Bricks past lavapipe's mapping limit (ResidentLevel::bind; the budget is planned to fit it,
  // so only where that estimate was short) are left out like unreadable ones.
  const std::vector<uint32_t> refused = images.bind(change.bind);
  const auto t1 = Clock::now();
  lv.resident = resident;
  std::vector<uint32_t> bound = change.bind;
  if (!refused.empty()) {
    std::vector<uint8_t> out(resident.size(), 0);
    for (uint32_t i : refused) out[i] = 1;
    std::erase_if(bound, [&](uint32_t i) { return out[i] != 0; });
    for (uint32_t i : refused) lv.resident[i] = 0;
  }
  if (!decoded && !bound.empty()) {  // read here, all of them: a remote store starts their chunks' reads at once
    std::vector<std::pair<uint32_t, uint32_t>> ahead;
    ahead.reserve(bound.size());
    for (uint32_t i : bound) ahead.emplace_back(lv.level, i);
    reader_.prefetch_bricks(ahead);
  }
  Written written = write_bricks(k, bound, decoded);
  if (!refused.empty()) {
    written.failed.insert(written.failed.end(), refused.begin(), refused.end());
    if (written.first_error.empty())
      written.first_error = "left out: lavapipe's mappings of sparse pages would pass vm.max_map_count "
                            "(sysctl -w vm.max_map_count=262144 raises it)";
  }
  // Bricks that could not be read (corrupt, truncated): unbound again and treated as missing, so
  // their blocks are skipped and the frame renders without them.
  for (uint32_t i : written.failed) lv.resident[i] = 0;
  images.unbind(written.failed);  // the refused ones are not bound: left alone
  stats.bricks_bound = change.bind.size() - written.failed.size();
  stats.bricks_unbound = change.unbind.size();
  stats.bricks_failed = written.failed.size();
  if (k > 0) stats.coarse_bricks_failed = written.failed.size();
  stats.bytes_uploaded = written.bytes;
  stats.first_error = written.first_error;
  stats.direct = images.direct_upload();
  stats.bind_ms = ms_between(t0, t1);
  stats.upload_ms = ms_between(t1, Clock::now());
  return stats;
}

void SparseVolume::derive_ranges() {
  const BlockGrid& grid = renderer_.grid();
  std::vector<uint32_t> ranges;
  if (multires()) {
    // Coarse texel per fine texel of the stand-in: 2^-(levels between them).
    const double scale = 1.0 / double(1u << (levels_[1].level - levels_[0].level));
    multires_block_ranges(levels_[0], levels_[1], grid, scale, ranges, lod_, SampleApron{apron_},
                          prefix_.empty() ? nullptr : &prefix_);
  } else if (levels_[0].channels > 1) {
    ranges = channel_block_ranges(levels_[0], grid, apron_);
  } else {
    ranges = sparse_block_ranges(levels_[0], grid, apron_);
  }
  count_uncovered(ranges);
  renderer_.set_block_ranges(std::move(ranges), lod_);
}

void SparseVolume::count_uncovered(const std::vector<uint32_t>& ranges) {
  uncovered_blocks_ = 0;
  if (prefix_.empty()) return;
  const LevelResidency& fine = levels_[0];
  const BlockGrid& grid = renderer_.grid();
  if (fine.channels > 1) {  // a block counts once if any channel occupied there is absent
    const size_t n = grid.block_count(), m = fine.summary_grid.block_count(), table = prefix_.size() / fine.channels;
    std::vector<uint8_t> uncovered(n, 0);
    for (uint32_t c = 0; c < fine.channels; ++c) {
      const std::vector<uint32_t> own(fine.summary_ranges.begin() + c * m, fine.summary_ranges.begin() + (c + 1) * m);
      const std::vector<uint32_t> summary = fine.summary_grid.block == grid.block ? own
                                                                                   : merge_block_ranges(own, fine.summary_grid, grid);
      const std::vector<uint32_t> prefix(prefix_.begin() + c * table, prefix_.begin() + (c + 1) * table);
      for (size_t i = 0; i < n; ++i)
        uncovered[i] |= range_occupied(summary[i], prefix) && ranges[c * n + i] == shader::kChannelAbsent;
    }
    uncovered_blocks_ = uint64_t(std::count(uncovered.begin(), uncovered.end(), uint8_t(1)));
    return;
  }
  // Summaries merged at the renderer's block size (what plan_stream gives) are used as they are.
  std::vector<uint32_t> merged;
  const std::vector<uint32_t>& summary = fine.summary_grid.block == grid.block
                                             ? fine.summary_ranges
                                             : (merged = merge_block_ranges(fine.summary_ranges, fine.summary_grid, grid));
  for (size_t i = 0; i < summary.size(); ++i)
    uncovered_blocks_ += range_occupied(summary[i], prefix_) && ranges[i] == kBlockNotResident;
}

std::vector<uint8_t> SparseVolume::read_resident_brick(size_t k, uint32_t brick) const {
  const LevelResidency& lv = levels_.at(k);
  if (brick >= lv.resident.size() || !lv.resident[brick]) throw Error("internal error: brick is not resident");
  return renderer_.levels()[k]->read_brick(brick);
}

uint64_t SparseVolume::resident_bytes() const {
  uint64_t bytes = 0;
  for (const auto& level : renderer_.levels()) bytes += level->resident_bytes();
  return bytes;
}

uint64_t SparseVolume::pool_bytes() const {
  uint64_t bytes = 0;
  for (const auto& level : renderer_.levels()) bytes += level->pool_bytes();
  return bytes;
}

}  // namespace sparsecast
