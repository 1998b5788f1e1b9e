#pragma once
// What convert_channels_to_scv and the distributed convert (parallel_convert.cpp) share: the
// header planned from channel 0's source, and the bytes after the last summary chunk (indexes,
// metadata, directory), so that both write the same file.
#include <atomic>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "convert/brick_converter.hpp"
#include "convert/index_spill.hpp"
#include "convert/level_builder.hpp"
#include "convert/range_kernels.hpp"
#include "io/scv_format.hpp"

namespace sparsecast::convert_detail {

// One channel's levels as its pyramid left them: level records (raw and compressed bytes of that
// channel; index offsets unset), brick and summary entries with absolute offsets.
struct ChannelLevels {
  std::vector<scv::Level> levels;
  std::vector<std::vector<scv::BrickEntry>> bricks;
  std::vector<std::vector<scv::SummaryEntry>> summaries;
  Range range;
};

// Feeds level 0's slices [z_begin, z_end) (z_begin a multiple of the brick depth) to `top` slab by
// slab: rows read by the band tasks where the source reads rows, otherwise slabs double-buffered.
// report(z) after each slab, with z the slices done up to; `reads` (if set) counts the input's
// bytes read and the time spent in the reads (summed over the threads that read).
struct ReadCounts {
  std::atomic<uint64_t> bytes{0}, nanoseconds{0};
};
void feed_level0(SlabSource& source, LevelBuilder& top, uint32_t z_begin, uint32_t z_end,
                 const std::function<void(uint32_t)>& report, ReadCounts* reads);

// The header of `C` channels shaped like `source` (its directory offset and value range unset);
// throws Error for sizes, spacing or an origin the reader would refuse.
scv::Header plan_header(const SlabSource& source, const ConvertOptions& options, uint32_t C);

// Indexes (level by level, channel after channel), metadata and directory, to be written at file
// offset `at`; sets header's directory offset and value range, and stats' brick counts.
std::vector<uint8_t> encode_tail(scv::Header& header, const std::vector<ChannelLevels>& channels, uint64_t at,
                                 const std::string& description, const nlohmann::json& source_metadata,
                                 const std::vector<ChannelDisplay>& display, ConvertStats& stats,
                                 const nlohmann::json& external = nullptr);  // the metadata's "external" (in-place indexes)

// The same bytes handed to `write` in pieces, the brick entries of every level taken from `spill`
// where it is set (the one-process convert: ChannelLevels' bricks are empty then), so that the
// index is never held whole; returns the offset after the tail.
uint64_t write_tail(scv::Header& header, const std::vector<ChannelLevels>& channels, uint64_t at,
                    const std::string& description, const nlohmann::json& source_metadata,
                    const std::vector<ChannelDisplay>& display, ConvertStats& stats, const nlohmann::json& external,
                    const IndexSpill* spill, const std::function<void(const void*, size_t)>& write);

}  // namespace sparsecast::convert_detail
