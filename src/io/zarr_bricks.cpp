// In-place bricks of a Zarr store (zarr_bricks.hpp): one decoded chunk per brick read at most,
// kept in an LRU bounded by bytes; the identity an index records of each level.
#include "io/zarr_bricks.hpp"

#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/checked.hpp"
#include "io/sample_format.hpp"
#include "io/zarr_codec.hpp"
#include "io/zarr_unit.hpp"

namespace sparsecast {
namespace zarr {
namespace {

namespace fs = std::filesystem;


// Chunks per spatial axis of `a` (x, y, z).
std::array<uint64_t, 3> chunk_grid(const OpenedArray& a) {
  const uint64_t uz = a.ax_z >= 0 ? a.meta.unit[a.ax_z] : 1;
  return {checked::ceil_div(uint64_t(a.info.dims[0]), a.meta.unit[a.ax_x]),
          checked::ceil_div(uint64_t(a.info.dims[1]), a.meta.unit[a.ax_y]),
          checked::ceil_div(uint64_t(a.info.dims[2]), uz)};
}

std::vector<uint64_t> chunk_index(const OpenedArray& a, uint64_t ix, uint64_t iy, uint64_t iz) {
  std::vector<uint64_t> u(a.meta.ndim());
  for (size_t k = 0; k < a.meta.ndim(); ++k) u[k] = a.position[k] / a.meta.unit[k];
  u[a.ax_x] = ix;
  u[a.ax_y] = iy;
  if (a.ax_z >= 0) u[a.ax_z] = iz;
  return u;
}

std::string hex_crc(uint32_t crc, uint64_t bytes) {
  char text[40];
  std::snprintf(text, sizeof text, "%08x:%" PRIx64, crc, bytes);
  return text;
}

}  // namespace

std::string brick_alignment_problem(const OpenedArray& a, const Dims& brick) {
  if (a.meta.sharded) return "it is sharded (in-place streaming reads unsharded chunks only)";
  const uint64_t unit[3] = {a.meta.unit[a.ax_x], a.meta.unit[a.ax_y], a.ax_z >= 0 ? a.meta.unit[a.ax_z] : 1};
  for (int k = 0; k < 3; ++k)
    if (unit[k] % brick[k] != 0 && unit[k] < a.info.dims[k])
      return "its chunks (" + std::to_string(unit[0]) + "x" + std::to_string(unit[1]) + "x" + std::to_string(unit[2]) +
             ") are not multiples of the brick shape " + format_dims(brick);
  return "";
}

std::string metadata_crc(const OpenedArray& a) {
  // The bytes as stored: any edit of the array's metadata or of the group's attributes changes it.
  std::vector<uint8_t> all;
  const auto add = [&](const std::string& key) {
    ReadRequest r;
    r.key = key;
    r.what = "'" + key + "'";
    r.max_bytes = uint64_t(16) << 20;
    const ReadResult res = a.store->read(r);
    const char* tag = res.missing ? "missing:" : "file:";
    all.insert(all.end(), tag, tag + std::strlen(tag));
    all.insert(all.end(), res.bytes.begin(), res.bytes.end());
  };
  add(a.meta.meta_file);  // its full key already
  if (!a.group.empty()) add(a.store->join(a.group, a.meta.zarr_format == 2 ? ".zattrs" : "zarr.json"));
  return hex_crc(scv::crc32(all.data(), all.size()), all.size());
}

std::vector<uint64_t> local_chunk_sizes(const OpenedArray& a) {
  if (is_url(a.meta.dir)) return {};
  const auto n = chunk_grid(a);
  std::vector<uint64_t> sizes;
  sizes.reserve(n[0] * n[1] * n[2]);
  for (uint64_t iz = 0; iz < n[2]; ++iz)
    for (uint64_t iy = 0; iy < n[1]; ++iy)
      for (uint64_t ix = 0; ix < n[0]; ++ix) {
        std::error_code ec;
        const uint64_t s = fs::file_size(a.store->join(a.meta.dir, a.meta.chunk_key(chunk_index(a, ix, iy, iz))), ec);
        sizes.push_back(ec ? 0 : s);  // absent: the fill value
      }
  return sizes;
}

std::string chunk_sizes_crc(const std::vector<uint64_t>& sizes) {
  if (sizes.empty()) return "";
  return hex_crc(scv::crc32(sizes.data(), sizes.size() * sizeof(uint64_t)), sizes.size());
}

uint64_t chunk_number(const OpenedArray& a, uint64_t x, uint64_t y, uint64_t z) {
  const auto n = chunk_grid(a);
  const uint64_t uz = a.ax_z >= 0 ? a.meta.unit[a.ax_z] : 1;
  return (z / uz * n[1] + y / a.meta.unit[a.ax_y]) * n[0] + x / a.meta.unit[a.ax_x];
}

}  // namespace zarr

ExternalBricks::ExternalBricks(const scv::External& external, const scv::Header& header,
                               const std::vector<scv::Level>& levels, const std::string& index_path, uint64_t cache_bytes)
    : location_(external.location), index_path_(index_path), header_(header), arrays_(levels.size()),
      cache_bytes_(cache_bytes) {
  std::shared_ptr<zarr::ChunkStore> store = zarr::open_store(external.location);
  const std::string where = "the in-place index '" + index_path + "' of '" + external.location + "'";
  {  // every level's metadata and the group's at once (a URL), not 2 x 4 round trips a level
    std::vector<std::string> nodes{external.location};
    for (const scv::ExternalLevel& x : external.levels) nodes.push_back(x.array);
    store->prefetch_node(nodes);
  }
  for (const scv::ExternalLevel& x : external.levels) {
    if (x.level >= levels.size() || !levels[x.level].external() || arrays_[x.level])
      throw Error("'" + index_path + "': the metadata's \"external\" names level " + std::to_string(x.level) +
                  ", which is not an external level of the file");
    auto a = std::make_unique<zarr::OpenedArray>();
    try {
      *a = zarr::open_array(store, x.array, {});
    } catch (const Error& e) {
      throw StaleIndex(where + " is stale: level " + std::to_string(x.level) + " cannot be opened (" + e.what() + ")");
    }
    if (zarr::metadata_crc(*a) != x.metadata_crc)
      throw StaleIndex(where + " is stale: the metadata of level " + std::to_string(x.level) + " ('" + x.array +
                       "') changed");
    if (a->info.dims != levels[x.level].dims || a->info.type != header.type)
      throw StaleIndex(where + " is stale: level " + std::to_string(x.level) + " is no longer " +
                       format_dims(levels[x.level].dims));
    if (!x.chunk_sizes.empty() && zarr::chunk_sizes_crc(zarr::local_chunk_sizes(*a)) != x.chunk_sizes)
      throw StaleIndex(where + " is stale: chunks of level " + std::to_string(x.level) + " ('" + x.array +
                       "') changed size, appeared or went");
    const std::string why = zarr::brick_alignment_problem(*a, header.brick);
    if (!why.empty()) throw StaleIndex(where + " is stale: level " + std::to_string(x.level) + ": " + why);
    arrays_[x.level] = std::move(a);
  }
  uint64_t largest = 1;  // the largest stored chunk any level may have
  for (size_t l = 0; l < levels.size(); ++l) {
    if (levels[l].external() && !arrays_[l])
      throw Error("'" + index_path + "': external level " + std::to_string(l) + " has no entry in \"external\"");
    if (arrays_[l]) largest = std::max(largest, chunk_request(*arrays_[l], 0, 0, 0).max_bytes);
  }
  // Reads ahead for a remote store: twice the requests in flight (one set answered while the next
  // is on the way), fewer where their answers could pass kMaxPrefetchBytes.
  if (zarr::is_url(external.location))
    window_ = size_t(std::clamp<uint64_t>(kMaxPrefetchBytes / largest, 1,
                                          uint64_t(std::max(4, 2 * zarr::http_options().most_in_flight()))));
}

zarr::ReadRequest ExternalBricks::chunk_request(const zarr::OpenedArray& a, uint64_t ix, uint64_t iy,
                                                uint64_t iz) const {
  const zarr::ArrayMeta& m = a.meta;
  const std::string key = m.chunk_key(zarr::chunk_index(a, ix, iy, iz));
  zarr::ReadRequest r;
  r.key = a.store->join(m.dir, key);
  r.what = "'" + r.key + "' (chunk " + key + ")";
  const uint64_t unit_bytes = m.unit_elements() * sample_size(m.format.type);
  r.max_bytes = unit_bytes + unit_bytes / 16 + 65536;  // as zarr_source: any encoding of the chunk
  r.cache = false;  // kept decoded here
  return r;
}

std::shared_ptr<const ExternalBricks::Chunk> ExternalBricks::decode(const zarr::OpenedArray& a, uint64_t ix,
                                                                    uint64_t iy, uint64_t iz, const std::string& brick,
                                                                    zarr::ReadRequest r, zarr::ReadResult res) const {
  const zarr::ArrayMeta& m = a.meta;
  if (res.missing)
    throw Error(r.what + ", which holds " + brick + ", is missing: the data changed since the index '" + index_path_ +
                "' was built (run sparsecast index again)");
  auto c = std::make_shared<Chunk>();
  c->stored = res.bytes.size();
  const uint64_t uz = a.ax_z >= 0 ? m.unit[a.ax_z] : 1;
  c->x0 = ix * m.unit[a.ax_x], c->y0 = iy * m.unit[a.ax_y], c->z0 = iz * uz;
  c->ex = std::min<uint64_t>(m.unit[a.ax_x], a.info.dims[0] - c->x0);
  c->ey = std::min<uint64_t>(m.unit[a.ax_y], a.info.dims[1] - c->y0);
  c->ez = std::min<uint64_t>(uz, a.info.dims[2] - c->z0);
  const size_t vs = voxel_size(a.info.type);
  c->voxels.resize(c->ex * c->ey * c->ez * vs);
  zarr::UnitBox box;
  box.nx = c->ex, box.ny = c->ey, box.nz = c->ez;
  box.dst = c->voxels.data();
  box.row_voxels = c->ex, box.rows_per_slice = c->ey;
  zarr::decode_unit(m, zarr::unit_axes(m, a.position, a.ax_x, a.ax_y, a.ax_z), vs, std::move(res.bytes), r.what, box);
  return c;
}

ExternalBricks::Wanted ExternalBricks::wanted_at(uint32_t level, uint64_t x, uint64_t y, uint64_t z) const {
  const zarr::OpenedArray& a = *arrays_.at(level);
  Wanted w;
  w.level = level;
  // Chunks per level < 2^56: dims < 2^32 per axis and chunks of at least the brick shape (16^3).
  w.key = uint64_t(level) << 56 | zarr::chunk_number(a, x, y, z);
  w.ix = x / a.meta.unit[a.ax_x], w.iy = y / a.meta.unit[a.ax_y], w.iz = z / (a.ax_z >= 0 ? a.meta.unit[a.ax_z] : 1);
  return w;
}

uint64_t ExternalBricks::chunk_of(const BrickAt& b) const {
  const Dims& S = header_.brick;
  return wanted_at(b.level, uint64_t(b.bx) * S[0], uint64_t(b.by) * S[1], uint64_t(b.bz) * S[2]).key;
}

std::shared_ptr<const ExternalBricks::Chunk> ExternalBricks::cached_locked(uint64_t key) const {
  auto it = cache_.find(key);
  if (it == cache_.end()) return nullptr;
  lru_.splice(lru_.begin(), lru_, it->second.at);
  return it->second.chunk;
}

void ExternalBricks::cache_locked(uint64_t key, std::shared_ptr<const Chunk> c) const {
  if (cache_.count(key)) return;
  lru_.push_front(key);
  cached_bytes_ += c->voxels.size();
  cache_[key] = {std::move(c), lru_.begin()};
  while (cached_bytes_ > cache_bytes_ && lru_.size() > 1) {
    const uint64_t old = lru_.back();
    lru_.pop_back();
    cached_bytes_ -= cache_[old].chunk->voxels.size();
    cache_.erase(old);
  }
}

void ExternalBricks::set_cache_bytes(uint64_t bytes) const {
  std::lock_guard<std::mutex> lock(mutex_);
  cache_bytes_ = bytes;
  while (cached_bytes_ > cache_bytes_ && lru_.size() > 1) {
    const uint64_t old = lru_.back();
    lru_.pop_back();
    cached_bytes_ -= cache_[old].chunk->voxels.size();
    cache_.erase(old);
  }
}

void ExternalBricks::top_up_locked() const {
  while (ahead_ < window_ && !wanted_.empty()) {
    const Wanted w = wanted_.front();
    wanted_.pop_front();
    if (cache_.count(w.key) || fetches_.count(w.key)) continue;
    const zarr::OpenedArray& a = *arrays_.at(w.level);
    auto f = std::make_shared<Fetch>();
    // submit() only queues the transfer (the transport's worker runs it): cheap under the lock.
    f->request = a.store->submit(chunk_request(a, w.ix, w.iy, w.iz));
    fetches_[w.key] = std::move(f);
    ++ahead_;
  }
}

void ExternalBricks::prefetch(const std::vector<BrickAt>& bricks) const {
  if (window_ == 0) return;
  const Dims& S = header_.brick;
  std::deque<Wanted> wanted;
  std::unordered_map<uint64_t, bool> seen;
  for (const BrickAt& b : bricks) {
    if (b.level >= arrays_.size() || !arrays_[b.level]) continue;  // not an external level
    const Wanted w = wanted_at(b.level, uint64_t(b.bx) * S[0], uint64_t(b.by) * S[1], uint64_t(b.bz) * S[2]);
    if (seen.emplace(w.key, true).second) wanted.push_back(w);
  }
  std::lock_guard<std::mutex> lock(mutex_);
  // Reads started ahead that the new list does not want: cancelled (dropping the handle does it).
  for (auto it = fetches_.begin(); it != fetches_.end();) {
    if (it->second->request && !it->second->decoding && !seen.count(it->first)) {
      --ahead_;
      it = fetches_.erase(it);
    } else {
      ++it;
    }
  }
  wanted_ = std::move(wanted);
  top_up_locked();
}

std::shared_ptr<const ExternalBricks::Chunk> ExternalBricks::chunk(uint32_t level, uint64_t x, uint64_t y, uint64_t z,
                                                                   const std::string& brick) const {
  const zarr::OpenedArray& a = *arrays_.at(level);
  const Wanted w = wanted_at(level, x, y, z);
  std::shared_ptr<Fetch> f;
  std::unique_ptr<zarr::Request> request;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    if (auto hit = cached_locked(w.key)) return hit;
    auto it = fetches_.find(w.key);
    if (it != fetches_.end() && it->second->decoding) {
      // Another thread decodes this chunk: its result, not a second read of the same chunk.
      f = it->second;
      decoded_.wait(lock, [&] { return f->done; });
      if (!f->error.empty()) throw Error(f->error);
      return f->chunk;
    }
    if (it == fetches_.end()) it = fetches_.emplace(w.key, std::make_shared<Fetch>()).first;
    f = it->second;
    f->decoding = true;
    if (f->request) --ahead_;
    request = std::move(f->request);  // null: not started ahead
  }
  std::shared_ptr<const Chunk> c;
  std::string error = "the read of the chunk holding " + brick + " failed (out of memory?)";
  struct Done {  // whatever happens, waiters wake and the next reads start
    const ExternalBricks& self;
    const Wanted& w;
    const std::shared_ptr<Fetch>& f;
    std::shared_ptr<const Chunk>& c;
    std::string& error;
    ~Done() {
      {
        std::lock_guard<std::mutex> lock(self.mutex_);
        f->done = true;
        f->chunk = c;
        f->error = c ? "" : error;
        auto it = self.fetches_.find(w.key);
        if (it != self.fetches_.end() && it->second == f) self.fetches_.erase(it);
        if (c) self.cache_locked(w.key, c);
        self.top_up_locked();
      }
      self.decoded_.notify_all();
    }
  } done{*this, w, f, c, error};
  zarr::ReadRequest r = chunk_request(a, w.ix, w.iy, w.iz);
  try {
    zarr::ReadResult res = request ? request->wait() : a.store->read(r);
    request.reset();
    c = decode(a, w.ix, w.iy, w.iz, brick, std::move(r), std::move(res));
  } catch (const Error& e) {
    error = e.what();
    throw;
  }
  // A copy: `return c` would move c out before `done` hands it to the waiters and the cache.
  std::shared_ptr<const Chunk> out = c;
  return out;
}

std::vector<uint8_t> ExternalBricks::read_brick(uint32_t level, uint32_t bx, uint32_t by, uint32_t bz,
                                                const scv::BrickEntry& e, size_t expected) const {
  const Dims& S = header_.brick;
  const uint64_t x0 = uint64_t(bx) * S[0], y0 = uint64_t(by) * S[1], z0 = uint64_t(bz) * S[2];
  const std::string brick = "brick (" + std::to_string(bx) + ", " + std::to_string(by) + ", " + std::to_string(bz) +
                            ") of level " + std::to_string(level);
  const auto c = chunk(level, x0, y0, z0, brick);
  const zarr::OpenedArray& a = *arrays_.at(level);
  const std::string changed = " since the index '" + index_path_ + "' was built (run sparsecast index again)";
  if (e.bytes != scv::kExternalSizeUnknown && c->stored != e.bytes)
    throw Error("the chunk of " + brick + " in '" + a.meta.dir + "' is " + std::to_string(c->stored) +
                " bytes, not the " + std::to_string(e.bytes) + " it was: the data changed" + changed);
  const size_t vs = voxel_size(header_.type);
  // The brick lies inside the chunk (brick_alignment_problem is empty for every external level).
  const uint64_t w = std::min<uint64_t>(S[0], a.info.dims[0] - x0), h = std::min<uint64_t>(S[1], a.info.dims[1] - y0),
                 d = std::min<uint64_t>(S[2], a.info.dims[2] - z0);
  if (w * h * d * vs != expected || x0 + w > c->x0 + c->ex || y0 + h > c->y0 + c->ey || z0 + d > c->z0 + c->ez)
    throw Error("internal error: " + brick + " is not inside one chunk");
  std::vector<uint8_t> out(expected);
  for (uint64_t z = 0; z < d; ++z)
    for (uint64_t y = 0; y < h; ++y)
      std::memcpy(&out[((z * h) + y) * w * vs],
                  &c->voxels[(((z0 - c->z0 + z) * c->ey + (y0 - c->y0 + y)) * c->ex + (x0 - c->x0)) * vs], w * vs);
  if (scv::crc32(out.data(), out.size()) != e.crc)
    throw Error(brick + " read from '" + a.meta.dir + "' differs from the one indexed: the data changed" + changed);
  return out;
}

}  // namespace sparsecast
