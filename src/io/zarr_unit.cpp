// A stored Zarr unit decoded into voxels (zarr_unit.hpp).
#include "io/zarr_unit.hpp"

#include <cstring>
#include <memory>

#include "io/sample_format.hpp"
#include "io/zarr_codec.hpp"
#include "util/error.hpp"

namespace sparsecast::zarr {

UnitAxes unit_axes(const ArrayMeta& m, const std::vector<uint64_t>& position, int ax_x, int ax_y, int ax_z) {
  UnitAxes a{ax_x, ax_y, ax_z, 0};
  for (size_t k = 0; k < m.ndim(); ++k)
    if (int(k) != ax_x && int(k) != ax_y && int(k) != ax_z) a.base += (position[k] % m.unit[k]) * m.strides[k];
  return a;
}

void decode_unit(const ArrayMeta& m, const UnitAxes& axes, size_t voxel_bytes, std::vector<uint8_t> stored,
                 const std::string& what, const UnitBox& box) {
  size_t size = stored.size();
  if (m.unit_crc32c) {
    if (size < 4) throw Error(what + " is too short for its CRC-32C");
    size -= 4;
    const uint8_t* p = stored.data() + size;
    const uint32_t crc = uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24;
    if (crc32c(stored.data(), size) != crc) throw Error(what + " fails its CRC-32C check (corrupt chunk)");
  }
  const size_t ss = sample_size(m.format.type);
  const uint64_t unit_bytes = m.unit_elements() * ss;
  // Uninitialised: decode_chunk writes every byte or throws.
  std::unique_ptr<uint8_t[]> decoded(new uint8_t[unit_bytes]);
  decode_chunk(m.codec, stored.data(), size, decoded.get(), unit_bytes, what);
  stored = {};
  const uint64_t sx = m.strides[axes.ax_x], sy = m.strides[axes.ax_y], sz = axes.ax_z >= 0 ? m.strides[axes.ax_z] : 0;
  std::vector<uint8_t> line(sx == 1 ? 0 : box.nx * ss);
  for (uint64_t z = 0; z < box.nz; ++z)
    for (uint64_t y = 0; y < box.ny; ++y) {
      // Every element index is below unit_elements: the box lies in the unit (each coordinate is
      // below the unit's extent on its axis) and base is a position inside the unit's other axes.
      const uint64_t first = axes.base + (box.z0 + z) * sz + (box.y0 + y) * sy + box.x0 * sx;
      const uint8_t* src = decoded.get() + first * ss;
      if (sx != 1) {
        for (uint64_t i = 0; i < box.nx; ++i) std::memcpy(&line[i * ss], decoded.get() + (first + i * sx) * ss, ss);
        src = line.data();
      }
      convert_samples(m.format, src, box.nx, box.dst + ((z * box.rows_per_slice + y) * box.row_voxels) * voxel_bytes);
    }
}

}  // namespace sparsecast::zarr
