#pragma once
// The bricks of an in-place index's external levels (formats/scv.md, "In-place indexes"), read
// from their Zarr store: the chunk holding a brick is fetched through io/chunk_store, decoded by
// io/zarr_codec into voxels and kept in a bounded cache of decoded chunks, and the brick is cut
// out of it. A brick lies inside one chunk (the index builder requires chunks that are multiples
// of the brick shape), so a brick costs at most one chunk read, and the chunk's other bricks
// follow from the cache. Also the identity that an index records of each level (metadata CRC,
// chunk sizes) for the staleness check, computed here for the builder and the reader alike.
#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "io/scv_format.hpp"
#include "io/zarr_array.hpp"
#include "util/error.hpp"

namespace sparsecast {

// An index that no longer describes its data (a metadata file or a chunk size changed, the
// dataset moved): never trusted; render/view rebuild it (convert/zarr_index.hpp).
class StaleIndex : public Error {
 public:
  using Error::Error;
};

namespace zarr {

// Why the bricks of `brick` shape do not each lie in one chunk of `a` ("" when they do): every
// chunk extent is a multiple of the brick's, or covers the whole axis.
std::string brick_alignment_problem(const OpenedArray& a, const Dims& brick);
// "crc32:bytes" (hex) of the array's metadata file and its group's attributes, as stored.
std::string metadata_crc(const OpenedArray& a);
// The stored size of every chunk of a local array (0: absent), z-row by row, x fastest; empty for
// a remote store (its sizes are not asked for up front).
std::vector<uint64_t> local_chunk_sizes(const OpenedArray& a);
std::string chunk_sizes_crc(const std::vector<uint64_t>& sizes);  // "" for none
// The linear number (x fastest) of the chunk holding voxel (x, y, z) of `a`.
uint64_t chunk_number(const OpenedArray& a, uint64_t x, uint64_t y, uint64_t z);

}  // namespace zarr

class ExternalBricks {
 public:
  // Opens every external level's array and checks it against what the index recorded: its
  // metadata CRC, dimensions and type, and for a local store every chunk's size; a difference is
  // a StaleIndex naming the level. `cache_bytes` bounds the decoded chunks kept.
  ExternalBricks(const scv::External& external, const scv::Header& header, const std::vector<scv::Level>& levels,
                 const std::string& index_path, uint64_t cache_bytes = uint64_t(256) << 20);
  // The voxels (x fastest, clipped at the level's edge: `expected` bytes) of an external brick
  // whose entry is `e` (bytes != 0). The chunk's stored size must equal the entry's (unless not
  // recorded) and the voxels' CRC-32 the entry's; otherwise an Error naming the chunk and saying
  // that the data changed since the index was built. Safe from several threads.
  std::vector<uint8_t> read_brick(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz, const scv::BrickEntry& e,
                                  size_t expected) const;
  const std::string& location() const { return location_; }

 private:
  struct Chunk {
    std::vector<uint8_t> voxels;  // the chunk's voxels inside the level, x fastest
    uint64_t ex = 0, ey = 0, ez = 0, x0 = 0, y0 = 0, z0 = 0;
    uint64_t stored = 0;
  };
  std::shared_ptr<const Chunk> chunk(uint32_t level, uint64_t x, uint64_t y, uint64_t z, const std::string& brick) const;
  std::shared_ptr<const Chunk> decode(const zarr::OpenedArray& a, uint64_t ix, uint64_t iy, uint64_t iz,
                                      const std::string& brick) const;

  std::string location_, index_path_;
  scv::Header header_;
  std::vector<std::unique_ptr<zarr::OpenedArray>> arrays_;  // per index level; null for internal levels
  uint64_t cache_bytes_;
  mutable std::mutex mutex_;
  mutable std::list<uint64_t> lru_;  // most recent first
  struct Cached {
    std::shared_ptr<const Chunk> chunk;
    std::list<uint64_t>::iterator at;
  };
  mutable std::unordered_map<uint64_t, Cached> cache_;
  mutable uint64_t cached_bytes_ = 0;
};

}  // namespace sparsecast
