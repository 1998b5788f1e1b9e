// convert_to_scv: the header checks, one LevelBuilder per pyramid level fed slab by slab from the
// source (rows read by the band tasks, or slabs double-buffered), then indexes, metadata,
// directory and header.
#include "convert/brick_converter.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <vector>

#include "convert/level_builder.hpp"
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
using convert_detail::LevelBuilder;
using convert_detail::Output;
using convert_detail::Range;
using convert_detail::SlabBuffer;
using convert_detail::Workspace;

ConvertStats convert_to_scv(SlabSource& source, const std::string& output, const ConvertOptions& options) {
  const VolumeInfo info = source.info();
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
  header.spacing = options.spacing ? *options.spacing : info.spacing;
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(info.origin[a])) throw Error(source.description() + ": the origin is not finite");
  header.origin = info.origin;

  // Declared before `out`, so destroyed after it: the writer thread is stopped before the
  // buffers it may still be writing from (borrowed pieces) are freed.
  std::vector<std::unique_ptr<LevelBuilder>> levels(header.level_count);
  Output out(output, options.replace_output);
  Workspace workspace;
  workspace.zstd_level = options.zstd_level;
  workspace.pyramid = options.pyramid;
  workspace.banding = options.banding;
  header.pyramid = options.pyramid;
  Dims d = info.dims;
  std::vector<Dims> level_dims;
  for (uint32_t l = 0; l < header.level_count; ++l, d = scv::next_level_dims(d)) level_dims.push_back(d);
  for (int l = int(header.level_count) - 1; l >= 0; --l)
    levels[l] = std::make_unique<LevelBuilder>(level_dims[l], info.type, out, workspace,
                                               l + 1 < int(header.level_count) ? levels[l + 1].get() : nullptr);

  LevelBuilder& top = *levels[0];
  const uint32_t depth = top.slab_depth(), total = info.dims[2];
  if (source.reads_rows()) {
    // Each band task reads its own rows: pread copies them from the page cache into a buffer that
    // stays in cache. On the 4 GiB benchmark volume a mapping of the page cache read at 3.5 GB/s
    // on this VM and pread into a cache-sized buffer at 17 GB/s (docs/benchmarks.md).
    const BandRows read{
        [&source](uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) {
          source.read_rows(z, count, y, rows, dst);
        },
        [&source](uint32_t z, uint32_t count, uint32_t y, uint32_t rows) { source.prepare_rows(z, count, y, rows); }};
    for (uint32_t z = 0; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z);
      top.push_slab_rows(read, z, count);
      if (options.progress) options.progress(z + count, total);
    }
  } else {
    // Double-buffered: slab k + 1 is read on another thread while slab k is processed.
    auto current = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total));
    auto next = std::make_unique<SlabBuffer>(top.slice_bytes() * std::min(depth, total));
    std::future<void> reading;  // declared after the buffers: its destructor waits for the read
    source.read_slices(0, std::min(depth, total), current->data());
    for (uint32_t z = 0; z < total; z += depth) {
      const uint32_t count = std::min(depth, total - z), z_next = z + count;
      if (z_next < total)
        reading = std::async(std::launch::async, [&source, dst = next->data(), z_next, n = std::min(depth, total - z_next)] {
          source.read_slices(z_next, n, dst);
        });
      top.push_slab(current->data(), z, count);
      if (reading.valid()) reading.get();  // rethrows a read error
      std::swap(current, next);
      if (options.progress) options.progress(z_next, total);
    }
  }
  for (const auto& level : levels)
    if (!level->complete()) throw Error("internal error: pyramid level incomplete");

  for (auto& level : levels) level->write_indexes();
  const Range& range = levels[0]->value_range();
  header.value_min = std::isfinite(range.lo) ? range.lo : 0.0;
  header.value_max = std::isfinite(range.hi) ? range.hi : 0.0;

  std::time_t now = std::time(nullptr);
  char created[32];
  std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  nlohmann::json meta{{"source", source.description()}, {"converter", "sparsecast 0.1.0"}, {"created", created}};
  if (nlohmann::json extra = source.metadata(); extra.is_object() && !extra.empty()) meta["source_metadata"] = extra;
  const std::string metadata = meta.dump();
  const uint64_t metadata_offset = out.append(metadata.data(), metadata.size());
  scv::Directory directory{{}, metadata_offset, metadata.size()};
  ConvertStats stats;
  for (uint32_t l = 0; l < header.level_count; ++l) {
    directory.levels.push_back(levels[l]->level());
    stats.bricks += levels[l]->bricks().size();
    for (const auto& b : levels[l]->bricks()) stats.empty_bricks += b.bytes == 0;
  }
  const std::vector<uint8_t> dir = scv::encode_directory(directory);
  header.directory_offset = out.append(dir.data(), dir.size());
  stats.output_bytes = out.offset();

  out.finish();
  uint8_t header_bytes[scv::kHeaderBytes];
  scv::encode_header(header, header_bytes);
  // fseeko flushes what stdio still buffers: on a full disk that write is what fails (ENOSPC),
  // so say why, as a failed write does ("cannot seek" read as an internal error).
  if (fseeko(out.file().handle(), 0, SEEK_SET) != 0)
    throw Error("writing '" + output + "' failed: " + std::strerror(errno) + " (partial output removed)");
  out.file().write(header_bytes, sizeof header_bytes);
  out.file().commit();
  stats.input_bytes = info.byte_size();
  stats.levels = header.level_count;
  stats.value_min = header.value_min;
  stats.value_max = header.value_max;
  return stats;
}

}  // namespace sparsecast
