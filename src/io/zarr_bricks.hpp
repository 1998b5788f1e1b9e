#pragma once
// The bricks of an in-place index's external levels (formats/scv.md, "In-place indexes"), read
// from their Zarr store: the chunk holding a brick is fetched through io/chunk_store, decoded by
// io/zarr_codec into voxels and kept in a bounded cache of decoded chunks, and the brick is cut
// out of it. A brick lies inside one chunk (the index builder requires chunks that are multiples
// of the brick shape), so a brick costs at most one chunk read, and the chunk's other bricks
// follow from the cache. Also the identity that an index records of each level (metadata CRC,
// chunk sizes) for the staleness check, computed here for the builder and the reader alike.
#include <condition_variable>
#include <cstdint>
#include <deque>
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

  // A brick of an external level, by its brick coordinates.
  struct BrickAt {
    uint32_t level = 0, bx = 0, by = 0, bz = 0;
  };
  // The chunk holding a brick, as a number unique within this index: the bricks of one chunk
  // share it, and reading them one after the other costs one read and one decode.
  uint64_t chunk_of(const BrickAt& b) const;
  // For a remote store: the bricks about to be read, in the order they will be: their chunks'
  // reads are started in that order (each once; those decoded, in flight or being decoded left
  // out), a bounded number ahead of the decodes (kMaxPrefetchBytes of stored bytes at most, at
  // least twice the requests the store runs at once), so that the transport keeps its pool of
  // requests busy however few threads decode. Replaces the previous list: chunks of it not
  // started are dropped, and those started ahead and no longer wanted are cancelled. A local
  // store reads where the brick is read: nothing is started ahead.
  void prefetch(const std::vector<BrickAt>& bricks) const;
  // Bounds the decoded chunks kept (at least one is, however large).
  void set_cache_bytes(uint64_t bytes) const;
  static constexpr uint64_t kMaxPrefetchBytes = uint64_t(64) << 20;

 private:
  struct Chunk {
    std::vector<uint8_t> voxels;  // the chunk's voxels inside the level, x fastest
    uint64_t ex = 0, ey = 0, ez = 0, x0 = 0, y0 = 0, z0 = 0;
    uint64_t stored = 0;
  };
  // A chunk's read started ahead (request set) or being decoded (decoding), until it is cached.
  struct Fetch {
    std::unique_ptr<zarr::Request> request;  // taken by the thread that decodes it
    bool decoding = false, done = false;
    std::shared_ptr<const Chunk> chunk;  // when done without error
    std::string error;
  };
  struct Wanted {
    uint64_t key = 0;  // chunk_key
    uint32_t level = 0;
    uint64_t ix = 0, iy = 0, iz = 0;  // the chunk's position in chunks
  };
  std::shared_ptr<const Chunk> chunk(uint32_t level, uint64_t x, uint64_t y, uint64_t z, const std::string& brick) const;
  zarr::ReadRequest chunk_request(const zarr::OpenedArray& a, uint64_t ix, uint64_t iy, uint64_t iz) const;
  std::shared_ptr<const Chunk> decode(const zarr::OpenedArray& a, uint64_t ix, uint64_t iy, uint64_t iz,
                                      const std::string& brick, zarr::ReadRequest r, zarr::ReadResult res) const;
  Wanted wanted_at(uint32_t level, uint64_t x, uint64_t y, uint64_t z) const;  // of the chunk holding voxel (x, y, z)
  std::shared_ptr<const Chunk> cached_locked(uint64_t key) const;
  void cache_locked(uint64_t key, std::shared_ptr<const Chunk> c) const;
  void top_up_locked() const;  // starts wanted chunks until `window_` are in flight ahead

  std::string location_, index_path_;
  scv::Header header_;
  std::vector<std::unique_ptr<zarr::OpenedArray>> arrays_;  // per index level; null for internal levels
  mutable uint64_t cache_bytes_;
  size_t window_ = 0;  // chunks started ahead at most (0: a local store)
  mutable std::mutex mutex_;
  mutable std::condition_variable decoded_;  // a Fetch is done
  mutable std::unordered_map<uint64_t, std::shared_ptr<Fetch>> fetches_;
  mutable std::deque<Wanted> wanted_;
  mutable size_t ahead_ = 0;  // fetches_ with a request not yet taken
  mutable std::list<uint64_t> lru_;  // most recent first
  struct Cached {
    std::shared_ptr<const Chunk> chunk;
    std::list<uint64_t>::iterator at;
  };
  mutable std::unordered_map<uint64_t, Cached> cache_;
  mutable uint64_t cached_bytes_ = 0;
};

}  // namespace sparsecast
