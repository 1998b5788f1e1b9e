// convert_channels_to_scv_ranks (parallel_convert.hpp): the ranks' runs of slabs, the hand-over
// of open block layers, the top levels on rank 0, the placement of every rank's segments and the
// one file written with MPI-IO.
#include "convert/parallel_convert.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <optional>

#include "convert/level_builder.hpp"
#include "convert/scv_assembly.hpp"
#include "core/checked.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"

namespace sparsecast {

using namespace convert_detail;

namespace {

enum Tag { kHandoff = 11, kSink = 12, kEntries = 13 };

// Bytes of a message, written and read in order (the same binary on every rank).
struct Pack {
  std::vector<uint8_t> bytes;
  size_t at = 0;
  template <typename T>
  void put(const T& v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
  void put_bytes(const uint8_t* p, size_t n) { bytes.insert(bytes.end(), p, p + n); }
  template <typename T>
  T get() {
    T v;
    need(sizeof(T));
    std::memcpy(&v, bytes.data() + at, sizeof(T));
    at += sizeof(T);
    return v;
  }
  const uint8_t* get_bytes(size_t n) {
    need(n);
    at += n;
    return bytes.data() + at - n;
  }
  void need(size_t n) const {
    if (bytes.size() - at < n) throw Error("internal error: a short message between ranks");
  }
};

// Which level-0 slabs each rank takes: runs of units of 2^K slabs, so that levels 0..K of a run
// are its rank's alone (level l's slab j covers level-0 slabs [j 2^l, (j + 1) 2^l)). The largest
// K whose split gives no rank more than ceil(depth / N) + one brick depth of slices: then levels
// above K, built on rank 0, are at most 1/8^(K+1) of the work. K = 0 always passes (each rank at
// most ceil(S0 / N) slabs), so the loop ends.
struct Plan {
  uint32_t K = 0, unit_slabs = 1;
  std::vector<uint64_t> unit_begin;  // rank r: units [unit_begin[r], unit_begin[r + 1])
};

Plan plan_ranks(uint32_t S0, uint32_t dz, uint32_t D, uint32_t L, int N) {
  const uint64_t fair = (uint64_t(dz) + N - 1) / N + D;
  for (int K = int(L) - 1; K >= 0; --K) {
    Plan p;
    p.K = uint32_t(K);
    p.unit_slabs = 1u << K;
    const uint64_t units = (uint64_t(S0) + p.unit_slabs - 1) / p.unit_slabs;
    p.unit_begin.resize(N + 1);
    for (int r = 0; r <= N; ++r) p.unit_begin[r] = uint64_t(r) * units / N;
    uint64_t worst = 0;
    for (int r = 0; r < N; ++r) {
      const uint64_t per = uint64_t(p.unit_slabs) * D;
      worst = std::max(worst, std::min<uint64_t>(p.unit_begin[r + 1] * per, dz) - std::min<uint64_t>(p.unit_begin[r] * per, dz));
    }
    if (worst <= fair) return p;
  }
  throw Error("internal error: no split of the slabs over the ranks");
}

// A rank's bytes of the output: from spool offset `spool`, `size` bytes, at `global` in the file.
struct Segment {
  uint64_t key = 0, spool = 0, size = 0, global = 0;
};

std::vector<Segment> segments_of(const Output& out) {
  std::vector<Segment> segs;
  for (const Output::Mark& m : out.marks()) {
    if (!segs.empty() && segs.back().key == m.key) continue;  // two deferred chunks: one piece
    if (!segs.empty()) segs.back().size = m.offset - segs.back().spool;
    segs.push_back({m.key, m.offset, 0, 0});
  }
  if (!segs.empty()) segs.back().size = out.offset() - segs.back().spool;
  return segs;
}

// Every rank's segments in the file's order (segment_key); offsets from the header on. Returns
// the end of the last one.
uint64_t place(std::vector<Segment>& mine) {
  Pack p;
  for (const Segment& s : mine) p.put(s.key), p.put(s.size);
  const std::vector<std::vector<uint8_t>> all = mpi::allgather(p.bytes);
  struct Entry {
    uint64_t key, size;
    int rank;
    size_t index;
  };
  std::vector<Entry> entries;
  for (int r = 0; r < int(all.size()); ++r) {
    Pack q{all[r]};
    for (size_t i = 0; q.at < q.bytes.size(); ++i) {
      const uint64_t key = q.get<uint64_t>(), size = q.get<uint64_t>();
      entries.push_back({key, size, r, i});
    }
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) { return a.key < b.key; });
  uint64_t at = scv::kHeaderBytes;
  for (size_t i = 0; i < entries.size(); ++i) {
    if (i && entries[i].key == entries[i - 1].key) throw Error("internal error: two ranks wrote one piece of the file");
    if (entries[i].rank == mpi::rank()) mine[entries[i].index].global = at;
    at += entries[i].size;
  }
  return at;
}

// The file offset of spool offset `offset` (inside one of the segments, sorted by spool).
uint64_t global_offset(const std::vector<Segment>& segs, uint64_t offset) {
  auto it = std::upper_bound(segs.begin(), segs.end(), offset, [](uint64_t o, const Segment& s) { return o < s.spool; });
  if (it == segs.begin() || offset >= std::prev(it)->spool + std::prev(it)->size)
    throw Error("internal error: an entry outside every segment");
  --it;
  return it->global + (offset - it->spool);
}

// Copies the segments from the spool into the shared file.
void copy_segments(int fd, const std::string& spool, const std::vector<Segment>& segs, mpi::SharedFile& file) {
  std::vector<uint8_t> buffer(size_t(8) << 20);
  {
    for (const Segment& s : segs)
      for (uint64_t done = 0; done < s.size;) {
        const size_t n = size_t(std::min<uint64_t>(buffer.size(), s.size - done));
        const ssize_t got = ::pread(fd, buffer.data(), n, off_t(s.spool + done));
        if (got <= 0) throw Error("cannot read back '" + spool + "': " + (got < 0 ? std::strerror(errno) : "short file"));
        file.write_at(s.global + done, buffer.data(), size_t(got));
        done += uint64_t(got);
      }
  }
}

// A builder's level record, value range and entries (offsets in the file), for rank 0.
void pack_level(Pack& p, uint32_t l, const LevelBuilder& b, const std::vector<Segment>& segs, uint64_t& bricks_written) {
  const scv::Level& lv = b.level();
  const size_t per_layer = size_t(lv.bricks[0]) * lv.bricks[1];
  const uint32_t D = b.slab_depth();
  const size_t first = size_t(b.z_begin() / D) * per_layer;
  const size_t end = std::min(b.bricks().size(), size_t((b.z_end() + D - 1) / D) * per_layer);
  p.put(l);
  p.put(lv);
  p.put(b.value_range());
  p.put(uint64_t(first)), p.put(uint64_t(end - first));
  uint8_t e[scv::kBrickEntryBytes];
  for (size_t i = first; i < end; ++i) {
    scv::BrickEntry entry = b.bricks()[i];
    if (entry.bytes) entry.offset = global_offset(segs, entry.offset), ++bricks_written;
    scv::encode_brick_entry(entry, e);
    p.put_bytes(e, sizeof e);
  }
  p.put(uint64_t(b.first_layer())), p.put(uint64_t(b.layers_done() - b.first_layer()));
  uint8_t s[scv::kSummaryEntryBytes];
  for (uint32_t i = b.first_layer(); i < b.layers_done(); ++i) {
    scv::SummaryEntry entry = b.summaries()[i];
    entry.offset = global_offset(segs, entry.offset);
    scv::encode_summary_entry(entry, s);
    p.put_bytes(s, sizeof s);
  }
}

// Rank 0: one rank's levels into the channel's (record byte counts summed, entries placed).
void unpack_levels(Pack& p, ChannelLevels& ch, std::vector<uint8_t>& seen_level, std::vector<uint64_t>& filled) {
  while (p.at < p.bytes.size()) {
    const uint32_t l = p.get<uint32_t>();
    const scv::Level lv = p.get<scv::Level>();
    const Range range = p.get<Range>();
    if (l >= ch.levels.size()) throw Error("internal error: a level number out of range");
    if (!seen_level[l]) {
      ch.levels[l] = lv;
      ch.levels[l].raw_bytes = ch.levels[l].compressed_bytes = 0;
      ch.bricks[l].resize(lv.brick_count());
      ch.summaries[l].resize(lv.blocks[2]);
      seen_level[l] = 1;
    }
    ch.levels[l].raw_bytes += lv.raw_bytes;
    ch.levels[l].compressed_bytes += lv.compressed_bytes;
    if (l == 0) ch.range.merge(range);
    const uint64_t first = p.get<uint64_t>(), count = p.get<uint64_t>();
    if (first + count > ch.bricks[l].size()) throw Error("internal error: brick entries out of range");
    for (uint64_t i = 0; i < count; ++i) ch.bricks[l][first + i] = scv::decode_brick_entry(p.get_bytes(scv::kBrickEntryBytes));
    const uint64_t sfirst = p.get<uint64_t>(), scount = p.get<uint64_t>();
    if (sfirst + scount > ch.summaries[l].size()) throw Error("internal error: summary entries out of range");
    for (uint64_t i = 0; i < scount; ++i)
      ch.summaries[l][sfirst + i] = scv::decode_summary_entry(p.get_bytes(scv::kSummaryEntryBytes));
    filled[l] += count + scount;
  }
}

}  // namespace

ConvertStats convert_channels_to_scv_ranks(const ChannelInputs& inputs, const std::string& output,
                                           const ConvertOptions& options, std::vector<RankFigures>* figures) {
  const auto start = std::chrono::steady_clock::now();
  const int R = mpi::rank(), N = mpi::size();
  if (inputs.count != 1)
    throw Error("a convert of " + std::to_string(inputs.count) +
                " channels is not distributed (yet): run it without mpirun, or convert one channel (--channel N)");
  std::unique_ptr<SlabSource> source = inputs.open(0);
  const VolumeInfo info = source->info();
  scv::Header header = plan_header(*source, options, 1);
  header.pyramid = options.pyramid;
  const std::string description = inputs.description.empty() ? source->description() : inputs.description;
  const nlohmann::json source_metadata = source->metadata();
  const uint32_t L = header.level_count, D = header.brick[2];
  std::vector<Dims> dims{info.dims};
  while (dims.size() < L) dims.push_back(scv::next_level_dims(dims.back()));
  const uint32_t S0 = checked::ceil_div(info.dims[2], D);
  const Plan plan = plan_ranks(S0, info.dims[2], D, L, N);
  const uint32_t K = plan.K;
  // Rank r's slices of level l <= K: a multiple of the brick depth (or the level's end) at both ends.
  const auto range_of = [&](int r, uint32_t l, uint32_t& zb, uint32_t& ze) {
    const uint64_t per = uint64_t(plan.unit_slabs >> l) * D;
    zb = uint32_t(std::min<uint64_t>(plan.unit_begin[r] * per, dims[l][2]));
    ze = uint32_t(std::min<uint64_t>(plan.unit_begin[r + 1] * per, dims[l][2]));
  };
  std::vector<int> active;
  for (int r = 0; r < N; ++r) {
    uint32_t zb, ze;
    range_of(r, 0, zb, ze);
    if (zb < ze) active.push_back(r);
  }
  const auto me = std::find(active.begin(), active.end(), R);
  const bool busy = me != active.end();
  const int prev = busy && me != active.begin() ? *std::prev(me) : -1;
  const int next = busy && std::next(me) != active.end() ? *std::next(me) : -1;

  // The output's temporary file, made by rank 0 (removed on an error or a signal), named to all.
  std::unique_ptr<AtomicFile> file;
  std::string temp;
  if (R == 0) {
    file = std::make_unique<AtomicFile>(output, options.replace_output);
    if (file->is_stream())
      throw Error("output '" + output + "' is not a regular file: the ranks of a distributed convert write into one file");
    temp = file->temp_path();
  }
  temp = mpi::broadcast(temp, 0);
  std::optional<SignalCleanup> temp_guard;  // rank 0 killed outright: the others remove its file
  if (R != 0) temp_guard.emplace(temp);

  // Declared before `out`: the writer thread stops before the buffers it may borrow are freed.
  std::vector<std::unique_ptr<LevelBuilder>> local, top;
  Output out(output + ".rank" + std::to_string(R), true);  // this rank's spool
  // Read back through its own descriptor and nameless from the start: a rank killed outright
  // (SIGKILL, no handler runs) leaves nothing behind.
  const int spool = ::open(out.file().temp_path().c_str(), O_RDONLY | O_CLOEXEC);
  if (spool < 0) throw Error("cannot read back '" + out.file().temp_path() + "': " + std::strerror(errno));
  struct CloseFd {
    int fd;
    ~CloseFd() { ::close(fd); }
  } spool_closer{spool};
  ::unlink(out.file().temp_path().c_str());
  Workspace ws;
  ws.zstd_level = options.zstd_level;
  ws.pyramid = options.pyramid;
  ws.banding = options.banding;
  ws.level0_slabs = S0;
  std::atomic<uint64_t> bytes_read{0};
  std::vector<uint8_t> sunk;  // level K + 1's slices made here, for rank 0
  uint32_t sunk_z0 = 0, sunk_count = 0;
  const size_t sink_slice = K + 1 < L ? size_t(dims[K + 1][0]) * dims[K + 1][1] * voxel_size(info.type) : 0;
  RankFigures mine;
  if (busy) {
    local.resize(K + 1);
    for (int l = int(K); l >= 0; --l)
      local[l] = std::make_unique<LevelBuilder>(dims[l], info.type, out, ws, l < int(K) ? local[l + 1].get() : nullptr,
                                                uint32_t(l));
    for (uint32_t l = 0; l <= K; ++l) {
      uint32_t zb, ze;
      range_of(R, l, zb, ze);
      local[l]->set_range(zb, ze);
    }
    if (K + 1 < L)
      local[K]->set_child_sink([&](const uint8_t* slices, uint32_t z0, uint32_t count) {
        if (sunk_count == 0) sunk_z0 = z0;
        if (z0 != sunk_z0 + sunk_count) throw Error("internal error: next-level slices out of order");
        sunk.insert(sunk.end(), slices, slices + count * sink_slice);
        sunk_count += count;
      });
    uint32_t zb, ze;
    range_of(R, 0, zb, ze);
    // Rank 0's share done stands for the whole: the ranks' runs are of one size (within a unit).
    const auto report = [&](uint32_t z) {
      if (R == 0 && options.progress) options.progress(z - zb, ze - zb);
    };
    feed_level0(*source, *local[0], zb, ze, report, &bytes_read);
    for (const auto& level : local)
      if (!level->complete()) throw Error("internal error: pyramid level incomplete");
    mine.slices = ze - zb;
  }
  source.reset();
  const auto phase = [&](const char* what) {
    if (std::getenv("SPARSECAST_MPI_PHASES"))
      std::fprintf(stderr, "rank %d: %s at %.3f s\n", R, what,
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  };
  phase("local slabs done");

  // Open block layers to the next run's rank, then this run's deferred ones finished with the
  // previous run's (a chain: the last rank receives first).
  if (next >= 0) {
    Pack p;
    for (uint32_t l = 0; l <= K; ++l) {
      const std::vector<LevelBuilder::OpenLayer> open = local[l]->take_handoff();
      p.put(uint32_t(open.size()));
      for (const auto& o : open) p.put(o.index), p.put(uint64_t(o.lo.size())), p.put_bytes(o.lo.data(), o.lo.size()),
                                     p.put_bytes(o.hi.data(), o.hi.size());
    }
    phase("handoff packed");
    mpi::send(next, kHandoff, p.bytes);
    phase("handoff sent");
  }
  if (prev >= 0) {
    Pack p{mpi::recv(prev, kHandoff)};
    for (uint32_t l = 0; l <= K; ++l) {
      std::vector<LevelBuilder::OpenLayer> open(p.get<uint32_t>());
      for (auto& o : open) {
        o.index = p.get<uint32_t>();
        const uint64_t n = p.get<uint64_t>();
        const uint8_t* lo = p.get_bytes(n);
        o.lo.assign(lo, lo + n);
        const uint8_t* hi = p.get_bytes(n);
        o.hi.assign(hi, hi + n);
      }
      if (l == 0) phase("handoff received");
      local[l]->finish_deferred(open);
    }
    phase("deferred finished");
  }

  // Levels above K on rank 0, fed slab by slab from every run's next-level slices in order.
  if (K + 1 < L) {
    if (R != 0 && busy) {
      Pack p;
      p.put(sunk_z0), p.put(sunk_count), p.put_bytes(sunk.data(), sunk.size());
      std::vector<uint8_t>().swap(sunk);
      mpi::send(0, kSink, p.bytes);
    }
    if (R == 0) {
      top.resize(L - K - 1);
      for (int l = int(L) - 1; l > int(K); --l)
        top[l - K - 1] = std::make_unique<LevelBuilder>(dims[l], info.type, out, ws,
                                                        l + 1 < int(L) ? top[l - K].get() : nullptr, uint32_t(l));
      LevelBuilder& first = *top[0];
      const uint32_t depth = dims[K + 1][2];
      std::vector<uint8_t> slab(size_t(std::min(D, depth)) * sink_slice);
      uint32_t slab_z0 = 0, filled = 0;
      const auto take = [&](const uint8_t* p, uint32_t z0, uint32_t n) {
        if (n && z0 != slab_z0 + filled) throw Error("internal error: next-level slices out of order");
        while (n > 0) {
          const uint32_t m = std::min(n, D - filled);
          std::memcpy(slab.data() + filled * sink_slice, p, m * sink_slice);
          filled += m, p += m * sink_slice, n -= m;
          if (filled == D || slab_z0 + filled == depth) {
            first.push_slab(slab.data(), slab_z0, filled);
            slab_z0 += filled, filled = 0;
          }
        }
      };
      phase("top built");
      if (busy) take(sunk.data(), sunk_z0, sunk_count);
      std::vector<uint8_t>().swap(sunk);
      for (int r : active)
        if (r != 0) {
          Pack p{mpi::recv(r, kSink)};
          const uint32_t z0 = p.get<uint32_t>(), count = p.get<uint32_t>();
          take(p.get_bytes(size_t(count) * sink_slice), z0, count);
        }
      for (const auto& level : top)
        if (!level->complete()) throw Error("internal error: pyramid level incomplete");
    }
  }

  phase("top levels done");
  // Every piece in its place: the segments' offsets from all ranks' lists, then the copies.
  out.finish();
  phase("spool written");
  if (std::fflush(out.file().handle()) != 0)
    throw Error("writing '" + out.file().temp_path() + "' failed: " + std::strerror(errno));
  std::vector<Segment> segs = segments_of(out);
  const uint64_t data_end = place(segs);
  mpi::SharedFile shared(temp);
  copy_segments(spool, out.file().temp_path(), segs, shared);
  phase("segments copied");

  Pack entries;
  for (uint32_t l = 0; l < local.size(); ++l) pack_level(entries, l, *local[l], segs, mine.bricks_written);
  for (uint32_t i = 0; i < top.size(); ++i) pack_level(entries, K + 1 + i, *top[i], segs, mine.bricks_written);
  ConvertStats stats;
  if (R == 0) {
    ChannelLevels ch;
    ch.levels.resize(L), ch.bricks.resize(L), ch.summaries.resize(L);
    std::vector<uint8_t> seen(L, 0);
    std::vector<uint64_t> filled(L, 0);
    unpack_levels(entries, ch, seen, filled);
    for (int r = 1; r < N; ++r) {
      Pack p{mpi::recv(r, kEntries)};
      unpack_levels(p, ch, seen, filled);
    }
    for (uint32_t l = 0; l < L; ++l)
      if (!seen[l] || filled[l] != ch.bricks[l].size() + ch.summaries[l].size())
        throw Error("internal error: level " + std::to_string(l) + "'s entries are not all placed");
    const std::vector<uint8_t> tail =
        encode_tail(header, std::vector<ChannelLevels>{ch}, data_end, description, source_metadata, inputs.display, stats);
    shared.write_at(data_end, tail.data(), tail.size());
    uint8_t header_bytes[scv::kHeaderBytes];
    scv::encode_header(header, header_bytes);
    shared.write_at(0, header_bytes, sizeof header_bytes);
    stats.output_bytes = data_end + tail.size();
    stats.input_bytes = info.byte_size();
    stats.levels = L;
    stats.value_min = header.value_min;
    stats.value_max = header.value_max;
  } else {
    mpi::send(0, kEntries, entries.bytes);
  }
  shared.close();
  mpi::barrier();  // every rank's bytes are in the file before it gets its name
  if (R == 0) file->commit();
  phase("committed");

  mine.bytes_read = bytes_read;
  mine.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  Pack f;
  f.put(mine);
  const std::vector<std::vector<uint8_t>> all = mpi::allgather(f.bytes);
  if (figures) {
    figures->clear();
    for (const auto& b : all) {
      Pack p{b};
      figures->push_back(p.get<RankFigures>());
    }
  }
  return stats;
}

}  // namespace sparsecast
