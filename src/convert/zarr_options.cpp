// resolve_zarr_options (zarr_writer.hpp): the export's chunk, shard and codec options checked
// against the brick file, defaults filled.
#include <algorithm>
#include <string>

#include "convert/zarr_writer.hpp"
#include "util/error.hpp"

namespace sparsecast {

ZarrExportOptions resolve_zarr_options(const ScvReader& reader, ZarrExportOptions o) {
  const scv::Header& h = reader.header();
  const size_t vs = voxel_size(h.type);
  if (o.zarr_version != 2 && o.zarr_version != 3) throw Error("--zarr-version must be 2 (OME-NGFF 0.4) or 3 (0.5)");
  if (o.chunk == Dims{0, 0, 0}) o.chunk = h.brick;
  for (uint32_t c : o.chunk)
    if (c == 0) throw Error("--chunk sizes must be positive");
  const auto voxels = [](const Dims& d) { return uint64_t(d[0]) * d[1] * d[2]; };
  // blosc takes at most 2^31 - 16 bytes; far smaller chunks are what Zarr tools expect anyway.
  if (voxels(o.chunk) * vs > (uint64_t(256) << 20)) throw Error("--chunk is larger than 256 MiB");
  if (o.zarr_version == 2) {
    if (o.shard != Dims{0, 0, 0}) throw Error("--shard needs --zarr-version 3 (Zarr v2 has no shards)");
  } else {
    // The shard of level 0 as written: at most the chunks the level needs (Writer does the same).
    const auto clamped = [&](const Dims& shard) {
      Dims d;
      for (int a = 0; a < 3; ++a)
        d[a] = uint32_t(std::min<uint64_t>(shard[a], (uint64_t(h.dims[a]) + o.chunk[a] - 1) / o.chunk[a] * o.chunk[a]));
      return d;
    };
    if (o.shard == Dims{0, 0, 0}) {
      // 4 chunks per axis (64 chunks, 4 MiB for one-brick chunks), fewer for big chunks so that a
      // shard stays within 256 MiB.
      for (uint32_t k : {4u, 2u, 1u}) {
        for (int a = 0; a < 3; ++a) o.shard[a] = uint32_t(std::min<uint64_t>(uint64_t(o.chunk[a]) * k, 1u << 31));
        if (voxels(clamped(o.shard)) * vs <= (uint64_t(256) << 20)) break;
      }
    }
    for (int a = 0; a < 3; ++a)
      if (o.shard[a] == 0 || o.shard[a] % o.chunk[a] != 0)
        throw Error("--shard " + std::to_string(o.shard[0]) + "," + std::to_string(o.shard[1]) + "," +
                    std::to_string(o.shard[2]) + " is not a multiple of the chunk " + std::to_string(o.chunk[0]) +
                    "," + std::to_string(o.chunk[1]) + "," + std::to_string(o.chunk[2]));
    // A task holds a whole shard's voxels (and its encoded bytes).
    if (voxels(clamped(o.shard)) * vs > (uint64_t(1) << 30)) throw Error("--shard is larger than 1 GiB");
    if (o.codec.kind == zarr::Compressor::Zlib) throw Error("zlib is not a Zarr v3 codec (use gzip)");
  }
  using zarr::Compressor;
  const int lv = o.codec.level;
  if (o.codec.kind == Compressor::Zstd && (lv < 1 || lv > 22)) throw Error("zstd level must be 1..22");
  if ((o.codec.kind == Compressor::Zlib || o.codec.kind == Compressor::Gzip || o.codec.kind == Compressor::Blosc) &&
      (lv < 0 || lv > 9))
    throw Error(std::string(zarr::compressor_name(o.codec.kind)) + " level must be 0..9");
  o.codec.typesize = vs;
  // One blosc block per chunk: one zstd stream over the whole chunk instead of blosc's automatic
  // blocks (16-32 KiB here), 12 % less time for the 4 GiB export at the same size (measured,
  // docs/benchmarks.md). Any reader decodes it: the block size is in each chunk's header.
  o.codec.blosc_blocksize = size_t(voxels(o.chunk)) * vs;  // at most 256 MiB (checked above)
  return o;
}

}  // namespace sparsecast
