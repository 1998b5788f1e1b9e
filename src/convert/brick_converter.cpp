// convert_to_scv and convert_channels_to_scv: the header checks, per channel one LevelBuilder per
// pyramid level fed slab by slab from the channel's source (rows read by the band tasks, or slabs
// double-buffered), then every channel's indexes, metadata, directory and header.
#include "convert/brick_converter.hpp"

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <cstdlib>
#include <ctime>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <vector>

#include "convert/level_builder.hpp"
#include "convert/scv_assembly.hpp"
#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/scv_format.hpp"

// Throughput notes (docs/benchmarks.md, "Converter"): the work is organised per slab of one brick
// depth, not per slice, so that every phase is one parallel loop with thousands of tasks; raw
// inputs are read by the band tasks themselves, a band's rows at a time, into buffers that stay in
// cache (others: the next slab on another thread while this one is processed); bricks are
// gathered a few at a time so that they are still in L2 when compressed; min/max, summaries and the
// 2x downsampling are typed loops the compiler vectorises (built with -O3, CMakeLists.txt); zstd
// contexts are reused per thread (creating one per 64 KiB brick cost more than compressing it);
// uniform ("empty") bricks are neither compressed nor checksummed twice, and neither re-read for
// the summaries of the blocks inside them nor downsampled (for_brick_runs).

namespace sparsecast {

using convert_detail::BandRows;
using convert_detail::ChannelLevels;
using convert_detail::LevelBuilder;
using convert_detail::Output;
using convert_detail::Range;
using convert_detail::SlabBuffer;
using convert_detail::Workspace;

namespace {

// Feeds `source` slab by slab through a fresh pyramid in `levels` (owned by the caller, declared
// before `out`, so that on an error the writer thread stops before the buffers it may still be
// writing from are freed). Slices done are reported as `done_before` + z of `total`.
ChannelLevels convert_channel(SlabSource& source, const scv::Header& header, Output& out, Workspace& workspace,
                              std::vector<std::unique_ptr<LevelBuilder>>& levels, const ConvertOptions& options,
                              uint64_t done_before, uint64_t total_slices) {
  const VolumeInfo& info = source.info();
  Dims d = info.dims;
  std::vector<Dims> level_dims;
  for (uint32_t l = 0; l < header.level_count; ++l, d = scv::next_level_dims(d)) level_dims.push_back(d);
  levels.clear();  // the previous channel's, whose pieces out.finish() saw written
  levels.resize(header.level_count);
  for (int l = int(header.level_count) - 1; l >= 0; --l)
    levels[l] = std::make_unique<LevelBuilder>(level_dims[l], info.type, out, workspace,
                                               l + 1 < int(header.level_count) ? levels[l + 1].get() : nullptr,
                                               uint32_t(l));
  // Progress as (slices, total) of all channels; both below 2^32 * 64, reported scaled into
  // uint32 when they pass it (the callback takes a fraction's two parts).
  const auto report = [&](uint32_t z) {
    if (!options.progress) return;
    uint64_t done = done_before + z, total = total_slices;
    while (total > UINT32_MAX) done /= 2, total /= 2;
    options.progress(uint32_t(done), uint32_t(total));
  };

  feed_level0(source, *levels[0], 0, info.dims[2], report, nullptr);
  for (const auto& level : levels)
    if (!level->complete()) throw Error("internal error: pyramid level incomplete");
  // Everything this channel queued is in the file before its builders (whose buffers the writer
  // may borrow) are replaced by the next channel's.
  out.finish();
  ChannelLevels result;
  for (const auto& level : levels) {
    result.levels.push_back(level->level());
    result.bricks.push_back(level->bricks());
    result.summaries.push_back(level->summaries());
  }
  result.range = levels[0]->value_range();
  return result;
}

std::string describe(const VolumeInfo& info) {
  return format_dims(info.dims) + " " + std::string(voxel_type_name(info.type));
}

}  // namespace

std::unique_ptr<SlabSource> open_channel(const ChannelInputs& inputs, uint32_t c, const VolumeInfo& first) {
  std::unique_ptr<SlabSource> source = inputs.open(c);
  const VolumeInfo& ci = source->info();
  if (ci.dims != first.dims || ci.type != first.type)
    throw Error("channel " + std::to_string(c) + " (" + source->description() + ") is " + describe(ci) +
                " but channel 0 is " + describe(first) + ": every channel needs the same size and type");
  return source;
}

namespace convert_detail {

void feed_level0(SlabSource& source, LevelBuilder& top, uint32_t z_begin, uint32_t z_end,
                 const std::function<void(uint32_t)>& report, ReadCounts* reads) {
  const size_t row_bytes = size_t(source.info().dims[0]) * voxel_size(source.info().type);
  const uint32_t depth = top.slab_depth(), total = z_end;
  // A read, counted where `reads` is set (the one-process convert passes none: no clock reads).
  const auto timed = [reads](uint64_t bytes, const auto& read) {
    if (!reads) return read();
    const auto start = std::chrono::steady_clock::now();
    read();
    reads->nanoseconds += uint64_t(
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - start).count());
    reads->bytes += bytes;
  };
  if (source.reads_rows()) {
    // Each band task reads its own rows: pread copies them from the page cache into a buffer that
    // stays in cache. On the 4 GiB benchmark volume a mapping of the page cache read at 3.5 GB/s
    // on this VM and pread into a cache-sized buffer at 17 GB/s (docs/benchmarks.md).
    const BandRows read{
        [&source, &timed, row_bytes](uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) {
          timed(uint64_t(count) * rows * row_bytes, [&] { source.read_rows(z, count, y, rows, dst); });
        },
        [&source](uint32_t z, uint32_t count, uint32_t y, uint32_t rows) { source.prepare_rows(z, count, y, rows); }};
    for (uint32_t z = z_begin; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z);
      top.push_slab_rows(read, z, count);
      report(z + count);
    }
  } else {
    // Double-buffered: slab k + 1 is read on another thread while slab k is processed.
    auto current = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total - z_begin));
    auto next = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total - z_begin));
    std::future<void> reading;  // declared after the buffers: its destructor waits for the read
    const uint32_t first = std::min(depth, total - z_begin);
    timed(top.slice_bytes() * first, [&] { source.read_slices(z_begin, first, current->data()); });
    for (uint32_t z = z_begin; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z), z_next = z + count;
      if (z_next < total)
        reading = std::async(std::launch::async, [&source, &timed, &top, dst = next->data(), z_next, n = std::min(depth, total - z_next)] {
          timed(top.slice_bytes() * n, [&] { source.read_slices(z_next, n, dst); });
        });
      top.push_slab(current->data(), z, count);
      if (reading.valid()) reading.get();  // rethrows a read error
      std::swap(current, next);
      report(z_next);
    }
  }
}

scv::Header plan_header(const SlabSource& source, const ConvertOptions& options, uint32_t C) {
  const VolumeInfo& info = source.info();
  // Whatever the source (OpenVDB bounding boxes, OME-XML sizes): sizes and spacing that the
  // reader would refuse (decode_header) are refused before anything is written.
  checked::volume_bytes(info.dims, info.type, source.description() + ": volume " + format_dims(info.dims));
  const Vec3 spacing = options.spacing ? *options.spacing : info.spacing;
  for (int a = 0; a < 3; ++a)
    if (!(std::isfinite(spacing[a]) && spacing[a] > 0))
      throw Error(source.description() + ": spacing " + std::to_string(spacing[a]) + " is not finite and > 0");
  scv::Header header;
  header.type = info.type;
  header.dims = info.dims;
  header.brick = scv::brick_shape_for(info.type);
  header.level_count = scv::level_count_for(info.dims, header.brick);
  header.spacing = spacing;
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(info.origin[a])) throw Error(source.description() + ": the origin is not finite");
  header.origin = info.origin;
  header.channels = C;
  return header;
}

std::vector<uint8_t> encode_tail(scv::Header& header, const std::vector<ChannelLevels>& channels, uint64_t at,
                                 const std::string& description, const nlohmann::json& source_metadata,
                                 const std::vector<ChannelDisplay>& display, ConvertStats& stats,
                                 const nlohmann::json& external) {
  std::vector<uint8_t> tail;
  write_tail(header, channels, at, description, source_metadata, display, stats, external, nullptr,
             [&](const void* data, size_t n) {
               tail.insert(tail.end(), static_cast<const uint8_t*>(data), static_cast<const uint8_t*>(data) + n);
             });
  return tail;
}

uint64_t write_tail(scv::Header& header, const std::vector<ChannelLevels>& channels, uint64_t at,
                    const std::string& description, const nlohmann::json& source_metadata,
                    const std::vector<ChannelDisplay>& display, ConvertStats& stats, const nlohmann::json& external,
                    const IndexSpill* spill, const std::function<void(const void*, size_t)>& write) {
  const uint32_t C = uint32_t(channels.size());
  uint64_t end = at;
  const auto put = [&](const void* data, size_t n) {
    const uint64_t offset = end;
    write(data, n);
    end += n;
    return offset;
  };
  // Indexes, level by level: channel 0's entries, then channel 1's, ... (one channel: as before).
  // The level record's byte counts are over all channels.
  scv::Directory directory;
  directory.channels = C;
  for (uint32_t l = 0; l < header.level_count; ++l) {
    scv::Level lv = channels[0].levels[l];
    lv.raw_bytes = lv.compressed_bytes = 0;
    std::vector<uint8_t> bytes;
    if (spill) {
      lv.brick_index_offset = end;
      for (uint32_t c = 0; c < C; ++c) {
        lv.raw_bytes += channels[c].levels[l].raw_bytes;
        lv.compressed_bytes += channels[c].levels[l].compressed_bytes;
        if (spill->entries(c, l) != lv.brick_count()) throw Error("internal error: brick index spill incomplete");
        end += spill->copy(c, l, write);
        stats.bricks += spill->entries(c, l);
        stats.empty_bricks += spill->empty(c, l);
      }
    }
    for (const ChannelLevels& ch : channels) {
      if (spill) break;
      lv.raw_bytes += ch.levels[l].raw_bytes;
      lv.compressed_bytes += ch.levels[l].compressed_bytes;
      const size_t pos = bytes.size();
      bytes.resize(pos + ch.bricks[l].size() * scv::kBrickEntryBytes);
      for (size_t i = 0; i < ch.bricks[l].size(); ++i) {
        scv::encode_brick_entry(ch.bricks[l][i], &bytes[pos + i * scv::kBrickEntryBytes]);
        stats.empty_bricks += ch.bricks[l][i].bytes == 0;
      }
      stats.bricks += ch.bricks[l].size();
    }
    if (!spill) lv.brick_index_offset = put(bytes.data(), bytes.size());
    bytes.clear();
    for (const ChannelLevels& ch : channels) {
      const size_t pos = bytes.size();
      bytes.resize(pos + ch.summaries[l].size() * scv::kSummaryEntryBytes);
      for (size_t i = 0; i < ch.summaries[l].size(); ++i)
        scv::encode_summary_entry(ch.summaries[l][i], &bytes[pos + i * scv::kSummaryEntryBytes]);
    }
    lv.summary_index_offset = put(bytes.data(), bytes.size());
    directory.levels.push_back(lv);
  }
  // The finite range over every channel (a channel of only non-finite voxels adds nothing).
  double lo = INFINITY, hi = -INFINITY;
  for (const ChannelLevels& ch : channels) {
    if (std::isfinite(ch.range.lo)) lo = std::min(lo, ch.range.lo);
    if (std::isfinite(ch.range.hi)) hi = std::max(hi, ch.range.hi);
  }
  header.value_min = std::isfinite(lo) ? lo : 0.0;
  header.value_max = std::isfinite(hi) ? hi : 0.0;

  // SOURCE_DATE_EPOCH (reproducible-builds.org): the time recorded, so that two converts of one
  // input (one process and N ranks, in the tests) give the same bytes.
  std::time_t now = std::time(nullptr);
  if (const char* epoch = std::getenv("SOURCE_DATE_EPOCH"); epoch && *epoch) {
    char* end = nullptr;
    const long long t = std::strtoll(epoch, &end, 10);
    if (*end || t < 0) throw Error("SOURCE_DATE_EPOCH must be a number of seconds, not '" + std::string(epoch) + "'");
    now = std::time_t(t);
  }
  char created[32];
  std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  nlohmann::json meta{{"source", description}, {"converter", "sparsecast 0.1.0"}, {"created", created}};
  if (source_metadata.is_object() && !source_metadata.empty()) meta["source_metadata"] = source_metadata;
  if (!display.empty()) meta["channels"] = scv::encode_channels(display);
  if (!external.is_null()) meta["external"] = external;
  const std::string metadata = meta.dump();
  directory.metadata_offset = put(metadata.data(), metadata.size());
  directory.metadata_bytes = metadata.size();
  const std::vector<uint8_t> dir = scv::encode_directory(directory);
  header.directory_offset = put(dir.data(), dir.size());
  return end;
}

}  // namespace convert_detail

ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options) {
  ChannelInputs one;
  one.open = [&source](uint32_t) {
    // A non-owning handle: the caller keeps the source.
    struct Borrowed : SlabSource {
      explicit Borrowed(SlabSource& s) : s(s) {}
      bool reads_rows() const override { return s.reads_rows(); }
      void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
        s.read_rows(z, count, y, rows, dst);
      }
      void prepare_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows) override { s.prepare_rows(z, count, y, rows); }
      const VolumeInfo& info() const override { return s.info(); }
      void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override { s.read_slices(z, count, dst); }
      std::string description() const override { return s.description(); }
      nlohmann::json metadata() const override { return s.metadata(); }
      SlabSource& s;
    };
    return std::unique_ptr<SlabSource>(std::make_unique<Borrowed>(source));
  };
  return convert_channels_to_scv(one, output, options);
}

ConvertStats convert_channels_to_scv(const ChannelInputs& inputs, const std::string& output,
                                     const ConvertOptions& options) {
  const uint32_t C = inputs.count;
  if (C == 0 || C > kMaxChannels)
    throw Error("a brick file holds 1.." + std::to_string(kMaxChannels) + " channels, not " + std::to_string(C));
  if (!inputs.display.empty() && inputs.display.size() != C)
    throw Error("internal error: channel display entries do not match the channel count");
  std::unique_ptr<SlabSource> source = inputs.open(0);
  const VolumeInfo info = source->info();
  scv::Header header = convert_detail::plan_header(*source, options, C);
  const std::string description = inputs.description.empty() ? source->description() : inputs.description;
  const nlohmann::json source_metadata = source->metadata();

  // Declared before `out`, so destroyed after it: the writer thread is stopped before the
  // buffers it may still be writing from (borrowed pieces) are freed.
  std::vector<std::unique_ptr<LevelBuilder>> levels;
  Output out(output, options.replace_output);
  Workspace workspace;
  workspace.zstd_level = options.zstd_level;
  workspace.pyramid = options.pyramid;
  workspace.banding = options.banding;
  workspace.level0_slabs = checked::ceil_div(info.dims[2], header.brick[2]);
  convert_detail::IndexSpill spill;
  workspace.spill = &spill;
  workspace.stream_top_bricks = true;
  header.pyramid = options.pyramid;
  std::vector<ChannelLevels> channels;
  for (uint32_t c = 0; c < C; ++c) {
    if (c > 0) source = open_channel(inputs, c, info);
    workspace.channel = c;  // the spill's key (and segment_key's, unused here)
    channels.push_back(convert_channel(*source, header, out, workspace, levels, options, uint64_t(c) * info.dims[2],
                                       uint64_t(C) * info.dims[2]));
    source.reset();
  }
  levels.clear();

  ConvertStats stats;
  // Everything queued is written first; the tail then goes straight to the file, in pieces.
  out.finish();
  stats.output_bytes = convert_detail::write_tail(header, channels, out.offset(), description, source_metadata,
                                                  inputs.display, stats, nullptr, &spill,
                                                  [&](const void* data, size_t n) { out.file().write(data, n); });

  uint8_t header_bytes[scv::kHeaderBytes];
  scv::encode_header(header, header_bytes);
  // fseeko flushes what stdio still buffers: on a full disk that write is what fails (ENOSPC),
  // so say why, as a failed write does ("cannot seek" read as an internal error).
  if (fseeko(out.file().handle(), 0, SEEK_SET) != 0)
    throw Error("writing '" + output + "' failed: " + std::strerror(errno) + " (partial output removed)");
  out.file().write(header_bytes, sizeof header_bytes);
  out.file().commit();
  stats.input_bytes = info.byte_size() * C;
  stats.levels = header.level_count;
  stats.value_min = header.value_min;
  stats.value_max = header.value_max;
  return stats;
}

}  // namespace sparsecast
