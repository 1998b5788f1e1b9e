// convert_channels_to_scv_ranks (parallel_convert.hpp): the ranks' runs of slabs, the hand-over
// of open block layers, the top levels on rank 0, channel after channel; then the placement of
// every rank's segments (rank_segments.hpp) and rank 0's indexes, directory and header.
#include "convert/parallel_convert.hpp"

#include <fcntl.h>
#include <tbb/global_control.h>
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
#include <thread>

#include "convert/level_builder.hpp"
#include "convert/rank_segments.hpp"
#include "convert/scv_assembly.hpp"
#include "core/checked.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"

namespace sparsecast {

using namespace convert_detail;

namespace {

enum Tag { kHandoff = 11, kSink = 12, kEntries = 13, kProgress = 14 };

double seconds_between(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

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

// Everything one channel's convert needs that is the same for every channel.
struct Job {
  int R = 0, N = 1;
  VolumeInfo info;
  uint32_t L = 0, D = 0, K = 0, C = 1;
  std::vector<Dims> dims;  // per level
  Plan plan;
  std::vector<int> active;  // the ranks with slices (all, unless N exceeds the units)
  int prev = -1, next = -1;
  bool busy = false;
  std::chrono::steady_clock::time_point start;
  // Rank r's slices of level l <= K: a multiple of the brick depth (or the level's end) at both ends.
  void range_of(int r, uint32_t l, uint32_t& zb, uint32_t& ze) const {
    const uint64_t per = uint64_t(plan.unit_slabs >> l) * D;
    zb = uint32_t(std::min<uint64_t>(plan.unit_begin[r] * per, dims[l][2]));
    ze = uint32_t(std::min<uint64_t>(plan.unit_begin[r + 1] * per, dims[l][2]));
  }
  uint32_t share(int r) const {
    uint32_t zb, ze;
    range_of(r, 0, zb, ze);
    return ze - zb;
  }
  void phase(const char* what, uint32_t c) const {
    if (std::getenv("SPARSECAST_MPI_PHASES"))
      std::fprintf(stderr, "rank %d: channel %u: %s at %.3f s (%d threads)\n", R, c, what,
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(),
                   int(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism)));
  }
};

// The progress line on rank 0, for the job as a whole: every rank posts its slices done (all
// channels) to the tally; rank 0 draws the sum of the latest counts over C x depth.
struct GlobalProgress {
  const ConvertOptions& options;
  mpi::Tally tally{kProgress};
  uint64_t total = 0;
  void post(const Job& job, uint64_t done) {
    tally.post(done);
    if (job.R == 0) draw();
  }
  void draw() {
    if (!options.progress) return;
    uint64_t done = tally.poll(), all = total;
    while (all > UINT32_MAX) done /= 2, all /= 2;  // the callback takes uint32 parts of a fraction
    options.progress(uint32_t(done), uint32_t(all));
  }
  // Rank 0: until every rank's slabs up to channel c are done, the line goes on (the others'
  // counts still arrive while rank 0 waits for their next-level slices).
  void wait_for_slabs(const Job& job, uint32_t c) {
    for (;;) {
      tally.poll();
      bool all_done = true;
      for (int r : job.active) all_done = all_done && tally.of(r) >= uint64_t(c + 1) * job.share(r);
      if (all_done) break;
      draw();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    draw();
  }
};

// One channel's share of this rank: its run of slabs (levels 0..K), the hand-over of the open
// block layers, on rank 0 the levels above K; its pieces spooled in `out`, its level parts
// appended to `parts`.
void convert_channel_share(const Job& job, uint32_t c, SlabSource& source, Output& out, Workspace& ws,
                           GlobalProgress& progress, ReadCounts& reads, RankFigures& mine,
                           std::vector<LevelPart>& parts) {
  const uint32_t K = job.K, L = job.L, D = job.D;
  const int R = job.R;
  const auto began = std::chrono::steady_clock::now();
  ws.channel = c;
  std::vector<std::unique_ptr<LevelBuilder>> local, top;
  std::vector<uint8_t> sunk;  // level K + 1's slices made here, for rank 0
  uint32_t sunk_z0 = 0, sunk_count = 0;
  const size_t sink_slice = K + 1 < L ? size_t(job.dims[K + 1][0]) * job.dims[K + 1][1] * voxel_size(job.info.type) : 0;
  uint32_t zb = 0, ze = 0;
  job.range_of(R, 0, zb, ze);
  if (job.busy) {
    local.resize(K + 1);
    for (int l = int(K); l >= 0; --l)
      local[l] = std::make_unique<LevelBuilder>(job.dims[l], job.info.type, out, ws,
                                                l < int(K) ? local[l + 1].get() : nullptr, uint32_t(l));
    for (uint32_t l = 0; l <= K; ++l) {
      uint32_t b, e;
      job.range_of(R, l, b, e);
      local[l]->set_range(b, e);
    }
    if (K + 1 < L)
      local[K]->set_child_sink([&](const uint8_t* slices, uint32_t z0, uint32_t count) {
        if (sunk_count == 0) sunk_z0 = z0;
        if (z0 != sunk_z0 + sunk_count) throw Error("internal error: next-level slices out of order");
        sunk.insert(sunk.end(), slices, slices + count * sink_slice);
        sunk_count += count;
      });
    const uint64_t before = uint64_t(c) * (ze - zb);
    feed_level0(source, *local[0], zb, ze, [&](uint32_t z) { progress.post(job, before + (z - zb)); }, &reads);
    for (const auto& level : local)
      if (!level->complete()) throw Error("internal error: pyramid level incomplete");
    mine.slices += ze - zb;
  }
  job.phase("local slabs done", c);
  const auto slabs_done = std::chrono::steady_clock::now();
  mine.slabs += seconds_between(began, slabs_done);

  // Open block layers to the next run's rank, sent from the builders' own buffers while this
  // rank goes on (the layers' indexes first, then each (min, max) buffer in place).
  mpi::Sends handoff;
  std::vector<std::vector<LevelBuilder::OpenLayer>> open(local.size());
  if (job.next >= 0) {
    Pack p;
    for (uint32_t l = 0; l <= K; ++l) {
      open[l] = local[l]->take_handoff();
      p.put(uint32_t(open[l].size()));
      for (const auto& o : open[l]) p.put(o.index);
    }
    mpi::send(job.next, kHandoff, p.bytes);
    for (uint32_t l = 0; l <= K; ++l)
      for (const auto& o : open[l]) {
        handoff.send(job.next, kHandoff, o.lo->data(), local[l]->partial_bytes());
        handoff.send(job.next, kHandoff, o.hi->data(), local[l]->partial_bytes());
      }
  }

  // Levels above K on rank 0, fed slab by slab from every run's next-level slices in order: its
  // own first, while the others still build theirs.
  uint32_t slab_z0 = 0, filled = 0;
  std::vector<uint8_t> slab;
  const auto take = [&](const uint8_t* p, uint32_t z0, uint32_t n) {
    if (n && z0 != slab_z0 + filled) throw Error("internal error: next-level slices out of order");
    const uint32_t depth = job.dims[K + 1][2];
    while (n > 0) {
      const uint32_t m = std::min(n, D - filled);
      std::memcpy(slab.data() + filled * sink_slice, p, m * sink_slice);
      filled += m, p += m * sink_slice, n -= m;
      if (filled == D || slab_z0 + filled == depth) {
        top[0]->push_slab(slab.data(), slab_z0, filled);
        slab_z0 += filled, filled = 0;
      }
    }
  };
  if (R == 0 && K + 1 < L) {
    top.resize(L - K - 1);
    for (int l = int(L) - 1; l > int(K); --l)
      top[l - K - 1] = std::make_unique<LevelBuilder>(job.dims[l], job.info.type, out, ws,
                                                      l + 1 < int(L) ? top[l - K].get() : nullptr, uint32_t(l));
    slab.resize(size_t(std::min(D, job.dims[K + 1][2])) * sink_slice);
    if (job.busy) take(sunk.data(), sunk_z0, sunk_count);
    std::vector<uint8_t>().swap(sunk);
    job.phase("own top slices done", c);
  }

  if (job.prev >= 0) {
    // The previous run's open layers: every level's indexes, then each (min, max) buffer,
    // received in place, merged into this run's deferred layers.
    Pack p{mpi::recv(job.prev, kHandoff)};
    std::vector<std::vector<LevelBuilder::OpenLayer>> previous(K + 1);
    for (uint32_t l = 0; l <= K; ++l) {
      previous[l].resize(p.get<uint32_t>());
      for (auto& o : previous[l]) o.index = p.get<uint32_t>();
    }
    for (uint32_t l = 0; l <= K; ++l) {
      for (auto& o : previous[l]) {
        o.lo = std::make_unique<SlabBuffer>(local[l]->partial_bytes());
        o.hi = std::make_unique<SlabBuffer>(local[l]->partial_bytes());
        mpi::recv_raw(job.prev, kHandoff, o.lo->data(), local[l]->partial_bytes());
        mpi::recv_raw(job.prev, kHandoff, o.hi->data(), local[l]->partial_bytes());
      }
      local[l]->finish_deferred(previous[l]);
    }
    job.phase("deferred finished", c);
  }

  if (K + 1 < L && R != 0 && job.busy) {
    Pack p;
    p.put(sunk_z0), p.put(sunk_count);
    mpi::send(0, kSink, p.bytes);
    mpi::send_raw(0, kSink, sunk.data(), size_t(sunk_count) * sink_slice);
    std::vector<uint8_t>().swap(sunk);
  }
  if (R == 0) progress.wait_for_slabs(job, c);
  if (R == 0 && K + 1 < L) {
    std::vector<uint8_t> slices;
    for (int r : job.active)
      if (r != 0) {
        Pack p{mpi::recv(r, kSink)};
        const uint32_t z0 = p.get<uint32_t>(), count = p.get<uint32_t>();
        slices.resize(size_t(count) * sink_slice);
        mpi::recv_raw(r, kSink, slices.data(), slices.size());
        take(slices.data(), z0, count);
      }
    for (const auto& level : top)
      if (!level->complete()) throw Error("internal error: pyramid level incomplete");
  }
  handoff.wait();
  job.phase("top levels done", c);
  // Everything this channel queued is in the spool before its builders (whose buffers the
  // writer may borrow) are freed.
  out.finish();
  for (uint32_t l = 0; l < local.size(); ++l) parts.push_back(part_of(c, l, *local[l]));
  for (uint32_t i = 0; i < top.size(); ++i) parts.push_back(part_of(c, K + 1 + i, *top[i]));
  mine.meeting += seconds_between(slabs_done, std::chrono::steady_clock::now());
}

}  // namespace

ConvertStats convert_channels_to_scv_ranks(const ChannelInputs& inputs, const std::string& output,
                                           const ConvertOptions& options, std::vector<RankFigures>* figures) {
  Job job;
  job.start = std::chrono::steady_clock::now();
  job.R = mpi::rank(), job.N = mpi::size();
  const int R = job.R, N = job.N;
  const uint32_t C = inputs.count;
  if (C == 0 || C > kMaxChannels)
    throw Error("a brick file holds 1.." + std::to_string(kMaxChannels) + " channels, not " + std::to_string(C));
  if (!inputs.display.empty() && inputs.display.size() != C)
    throw Error("internal error: channel display entries do not match the channel count");
  std::unique_ptr<SlabSource> source = inputs.open(0);
  job.info = source->info();
  const VolumeInfo& info = job.info;
  scv::Header header = plan_header(*source, options, C);
  header.pyramid = options.pyramid;
  const std::string description = inputs.description.empty() ? source->description() : inputs.description;
  const nlohmann::json source_metadata = source->metadata();
  job.C = C;
  job.L = header.level_count, job.D = header.brick[2];
  job.dims = {info.dims};
  while (job.dims.size() < job.L) job.dims.push_back(scv::next_level_dims(job.dims.back()));
  const uint32_t S0 = checked::ceil_div(info.dims[2], job.D);
  job.plan = plan_ranks(S0, info.dims[2], job.D, job.L, N);
  job.K = job.plan.K;
  for (int r = 0; r < N; ++r)
    if (job.share(r) > 0) job.active.push_back(r);
  const auto me = std::find(job.active.begin(), job.active.end(), R);
  job.busy = me != job.active.end();
  job.prev = job.busy && me != job.active.begin() ? *std::prev(me) : -1;
  job.next = job.busy && std::next(me) != job.active.end() ? *std::next(me) : -1;

  // The output's temporary file, made by rank 0 (removed on an error or a signal), named to all.
  std::unique_ptr<AtomicFile> file;
  std::string temp;
  if (R == 0) {
    file = std::make_unique<AtomicFile>(output, replace_if(options.replace_output));
    if (file->is_stream())
      throw Error("output '" + output + "' is not a regular file: the ranks of a distributed convert write into one file");
    temp = file->temp_path();
  }
  temp = mpi::broadcast(temp, 0);
  std::optional<SignalCleanup> temp_guard;  // rank 0 killed outright: the others remove its file
  if (R != 0) temp_guard.emplace(temp);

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
  ReadCounts reads;
  RankFigures mine;
  mine.threads = uint32_t(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
  GlobalProgress progress{options};
  progress.total = uint64_t(C) * info.dims[2];
  std::vector<LevelPart> parts;
  for (uint32_t c = 0; c < C; ++c) {
    if (c > 0) source = open_channel(inputs, c, info);
    convert_channel_share(job, c, *source, out, ws, progress, reads, mine, parts);
    source.reset();
  }

  // Every piece in its place: the segments' offsets from all ranks' lists, then the copies.
  const auto placing = std::chrono::steady_clock::now();
  if (std::fflush(out.file().handle()) != 0)
    throw Error("writing '" + out.file().temp_path() + "' failed: " + std::strerror(errno));
  std::vector<Segment> segs = segments_of(out);
  const uint64_t data_end = place(segs);
  RankFile shared(temp);
  shared.copy_segments(spool, out.file().temp_path(), segs);
  job.phase("segments copied", C - 1);
  const auto placed = std::chrono::steady_clock::now();
  mine.placing = seconds_between(placing, placed);

  Pack entries;
  for (const LevelPart& part : parts) pack_level(entries, part, segs, mine.bricks_written);
  ConvertStats stats;
  if (R == 0) {
    Assembly all(C, job.L);
    all.unpack(entries);
    for (int r = 1; r < N; ++r) {
      Pack p{mpi::recv(r, kEntries)};
      all.unpack(p);
    }
    all.check_complete();
    const std::vector<uint8_t> tail =
        encode_tail(header, all.channels, data_end, description, source_metadata, inputs.display, stats);
    shared.write_at(data_end, tail.data(), tail.size());
    uint8_t header_bytes[scv::kHeaderBytes];
    scv::encode_header(header, header_bytes);
    shared.write_at(0, header_bytes, sizeof header_bytes);
    stats.output_bytes = data_end + tail.size();
    stats.input_bytes = info.byte_size() * C;
    stats.levels = job.L;
    stats.value_min = header.value_min;
    stats.value_max = header.value_max;
  } else {
    mpi::send(0, kEntries, entries.bytes);
  }
  shared.close();
  mpi::barrier();  // every rank's bytes are in the file before it gets its name
  if (R == 0) file->commit();
  job.phase("committed", C - 1);

  const auto end = std::chrono::steady_clock::now();
  mine.finishing = seconds_between(placed, end);
  mine.bytes_read = reads.bytes;
  mine.reading = double(reads.nanoseconds) * 1e-9;
  mine.seconds = seconds_between(job.start, end);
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
