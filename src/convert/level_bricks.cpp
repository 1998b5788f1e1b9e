// LevelBuilder's bricks: a band's bricks gathered a few at a time, then per brick its range,
// uniformity, CRC and zstd frame.
#include <algorithm>
#include <cstring>
#include <type_traits>

#include "convert/level_builder.hpp"

namespace sparsecast::convert_detail {

// Gathers the band's bricks a few at a time (kGatherBytes: the group stays in L2 while it is
// ranged and compressed; gathering the whole band at once made every store a miss) with
// row-piece copies of 64 or 128 bytes per brick, then per brick: range, uniformity, CRC, zstd.
constexpr size_t kGatherBytes = 256 << 10;

template <typename T>
void LevelBuilder::make_band_bricks_as(const Slab& s, uint32_t band) {
  const uint32_t nx = level_.bricks[0];
  const uint32_t y0 = band * brick_[1], h = std::min(brick_[1], dims_[1] - y0);
  const size_t full_row = size_t(brick_[0]) * sizeof(T);
  const size_t full_brick = full_row * h * s.count;
  const uint32_t last_w = dims_[0] - (nx - 1) * brick_[0];
  const size_t last_row = size_t(last_w) * sizeof(T);
  const uint32_t group = uint32_t(std::max<size_t>(1, kGatherBytes / full_brick));
  std::vector<uint8_t>& gather = ws_.scratch.local().gather;
  gather.resize(full_brick * std::min(group, nx));

  BandOut& out = current_->bands[band];
  Bytes& payload = payload_of(band);
  payload.clear();
  // Room for the worst case at once (only what is written is ever touched): grown in steps, the
  // buffer was copied into fresh pages each time, and fresh pages are dear here (Output).
  payload.reserve(size_t(nx) * ZSTD_compressBound(full_brick));
  out.entries.assign(nx, scv::BrickEntry{});
  out.uniform.assign(nx, 0);
  out.range = Range{};
  out.raw = 0;
  for (uint32_t g0 = 0; g0 < nx; g0 += group) {
    const uint32_t g1 = std::min(nx, g0 + group);
    const bool narrow_last = g1 == nx;  // the level's last brick column may be narrower
    // Brick g0 + i starts at i * full_brick; the last one of the level has rows of last_row
    // bytes.
    auto copy_rows = [&](auto bytes) {
      for (uint32_t z = 0; z < s.count; ++z)
        for (uint32_t y = 0; y < h; ++y) {
          const uint8_t* src = s.row(s.z0 + z, y0 + y) + size_t(g0) * full_row;
          uint8_t* dst = gather.data() + (size_t(z) * h + y) * full_row;
          const uint32_t full = g1 - g0 - (narrow_last ? 1 : 0);
          for (uint32_t i = 0; i < full; ++i)
            std::memcpy(dst + i * full_brick, src + i * full_row, bytes);
          if (narrow_last)
            std::memcpy(gather.data() + full * full_brick + (size_t(z) * h + y) * last_row,
                        src + full * full_row, last_row);
        }
    };
    if (full_row == 64)
      copy_rows(std::integral_constant<size_t, 64>{});
    else if (full_row == 128)
      copy_rows(std::integral_constant<size_t, 128>{});
    else
      copy_rows(full_row);

    for (uint32_t bx = g0; bx < g1; ++bx) {
      const uint8_t* voxels = gather.data() + (bx - g0) * full_brick;
      const size_t bytes = bx + 1 < nx ? full_brick : last_row * h * s.count;
      const Range r = range_of(as<T>(voxels), bytes / sizeof(T));
      // Uniform: lo == hi, and for floats also bit-equal (+0 and -0 compare equal).
      const bool uniform = !r.non_finite && r.lo == r.hi &&
                           (!std::is_floating_point_v<T> ||
                            std::memcmp(voxels, voxels + sizeof(T), bytes - sizeof(T)) == 0);
      scv::BrickEntry& e = out.entries[bx];
      e.min = r.min();
      e.max = r.max();
      out.range.merge(r);
      out.raw += bytes;
      if (uniform) {
        out.uniform[bx] = 1;
        e.crc = ws_.crc_of_uniform(voxels, bytes, sizeof(T));  // no payload: CRC of the voxels
      } else if (external_) {  // in the Zarr store: its voxels' CRC, checked when read from there
        e.bytes = scv::kExternalSizeUnknown;
        e.crc = scv::crc32(voxels, bytes);
      } else {
        e.offset = payload.size();
        const size_t n = ws_.compress_into(voxels, bytes, payload);
        e.bytes = uint32_t(n);
        e.crc = scv::crc32(payload.data() + e.offset, n);
      }
    }
  }
}

void LevelBuilder::make_band_bricks(const Slab& s, uint32_t band) {
  scv::visit_voxel_type(type_, [&](auto tag) { make_band_bricks_as<decltype(tag)>(s, band); });
}

}  // namespace sparsecast::convert_detail
