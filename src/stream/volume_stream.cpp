#include "stream/volume_stream.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <unordered_map>

#include "maps/block_grid.hpp"
#include "util/error.hpp"

namespace sparsecast {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }
uint32_t key_level(uint64_t key) { return uint32_t(key >> 32); }
uint32_t key_brick(uint64_t key) { return uint32_t(key & 0xffffffffu); }

}  // namespace

VolumeStream::VolumeStream(VolumeRenderer& renderer, const ScvReader& reader, StreamRequest request,
                           std::vector<float> lut)
    : renderer_(renderer), reader_(reader), volume_(renderer, reader), request_(std::move(request)), lut_(std::move(lut)) {
  request_.progressive = true;
  request_.prefix = stream_prefix(lut_, renderer_.options().skip, uint32_t(std::max<size_t>(1, request_.channels.size())));
  // The decoded backlog is memory held for the volume: counted in the budget (1/16 of it, at most
  // kBytesInFlight, at least one brick).
  const auto& h = reader_.header();
  page_bytes_ = uint64_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
  bytes_in_flight_ = std::clamp<uint64_t>(request_.budget_bytes / 16, page_bytes_, kBytesInFlight);
  request_.host_reserve_bytes = bytes_in_flight_;
  request_.cache = &summaries_;
  // Decoded chunks of an in-place index: a quarter of the budget (the queue takes a chunk's bricks
  // together, so few are needed at once), 32 MiB at least, the default 256 MiB at most.
  reader_.set_chunk_cache_bytes(std::clamp<uint64_t>(request_.budget_bytes / 4, uint64_t(32) << 20, uint64_t(256) << 20));
  const auto t0 = Clock::now();
  plan_ = plan_stream(reader_, request_);
  timings_.plan_ms = ms_since(t0);
  start_fresh();
  timings_.start_ms = ms_since(t0) - timings_.plan_ms;
  // The worker starts at the first pump(): nothing competes with the first frame for the CPU.
}

VolumeStream::~VolumeStream() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void VolumeStream::start_fresh() {
  volume_.set_apron(request_.apron);
  volume_.set_residency_prefix(request_.prefix);
  volume_.set_channels(request_.channels);
  if (request_.frames) renderer_.prepare_pipeline(*request_.frames, plan_.split.images, bool(plan_.stand_in));
  const std::vector<uint8_t> none(plan_.plan.needed.size(), 0);  // brick slots (several channels: per channel)
  const ResidencyStats s = volume_.upload(plan_.level, request_.mapping, plan_.block, none,
                                                   plan_.split, plan_.stand_in ? &*plan_.stand_in : nullptr,
                                                   std::move(plan_.summaries));
  if (s.bricks_failed && first_error_.empty()) first_error_ = s.first_error;
  totals_.add(s);
  trim_summaries();
  stand_in_target_ = plan_.stand_in ? plan_.stand_in->resident : std::vector<uint8_t>{};
  failed_[0].assign(plan_.plan.needed.size(), 0);
  // The stand-in was uploaded whole: what is planned and not resident could not be read.
  failed_[1].assign(stand_in_target_.size(), 0);
  for (size_t i = 0; i < stand_in_target_.size(); ++i)
    if (stand_in_target_[i] && !volume_.stand_in().resident[i]) failed_[1][i] = 1;
  ++fresh_uploads_;
  maps_ = renderer_.set_lut(lut_);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ready_.clear();
    ready_bytes_ = 0;
  }
  queue_missing();
}

void VolumeStream::queue_missing() {
  const LevelResidency& fine = volume_.drawn();
  const LevelResidency& coarse = volume_.stand_in();
  std::deque<uint64_t> queue;
  // The stand-in's missing bricks first (they make the image complete), then the level drawn in
  // the plan's priority (in view, nearest first).
  if (plan_.stand_in)
    for (uint32_t i = 0; i < stand_in_target_.size(); ++i)
      if (stand_in_target_[i] && !coarse.resident[i] && !failed_[1][i]) queue.push_back(brick_key(coarse.level, i));
  // Bricks read together (an in-place index's chunk) stay together, at the place of the first of
  // them: a chunk is fetched and decoded once and its bricks follow while it is cached, however
  // small the chunk cache (for a brick file each brick is its own group: the plan's order).
  std::unordered_map<uint64_t, std::vector<uint32_t>> groups;
  std::vector<uint64_t> group_order;
  for (uint32_t i : plan_.plan.order)
    if (!fine.resident[i] && !failed_[0][i]) {
      const uint64_t g = reader_.brick_group(plan_.level, i);
      auto [it, fresh] = groups.try_emplace(g);
      if (fresh) group_order.push_back(g);
      it->second.push_back(i);
    }
  for (uint64_t g : group_order)
    for (uint32_t i : groups[g]) queue.push_back(brick_key(plan_.level, i));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    // Not what is decoded already, nor what the worker is decoding now (it would come twice).
    std::erase_if(queue, [&](uint64_t k) { return ready_.count(k) != 0 || decoding_keys_.count(k) != 0; });
    queue_ = std::move(queue);
    // A remote store starts the chunks' reads ahead, in the order the worker takes them.
    std::vector<std::pair<uint32_t, uint32_t>> ahead;
    ahead.reserve(queue_.size());
    for (uint64_t k : queue_) ahead.emplace_back(key_level(k), key_brick(k));
    reader_.prefetch_bricks(ahead);
  }
  wake_.notify_all();
}

void VolumeStream::worker() {
  constexpr size_t kBatch = 64;  // bricks decoded in one parallel loop
  const std::vector<uint32_t> channels = request_.channels;  // fixed for the engine's life
  try {
    for (;;) {
      std::vector<uint64_t> batch;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        // The backlog counts what pump() is applying too: decoded bytes never exceed the cap.
        wake_.wait(lock, [&] {
          return stop_ || (!queue_.empty() && ready_bytes_ + applying_bytes_ < bytes_in_flight_);
        });
        if (stop_) return;
        // No more than the backlog has room for (it never exceeds bytes_in_flight_ by a brick).
        const uint64_t room = std::max<uint64_t>(1, (bytes_in_flight_ - ready_bytes_ - applying_bytes_) / page_bytes_);
        while (!queue_.empty() && batch.size() < std::min<uint64_t>(kBatch, room))
          batch.push_back(queue_.front()), queue_.pop_front();
        decoding_ = batch.size();
        decoding_keys_.insert(batch.begin(), batch.end());
      }
      std::vector<DecodedBrick> out(batch.size());
      tbb::parallel_for(size_t(0), batch.size(), [&](size_t k) {
        out[k] = decode_brick(reader_, key_level(batch[k]), key_brick(batch[k]), channels);
      });
      {
        std::lock_guard<std::mutex> lock(mutex_);
        for (size_t k = 0; k < batch.size(); ++k) {
          auto [it, inserted] = ready_.try_emplace(batch[k]);
          if (!inserted) ready_bytes_ -= it->second.texels.size();  // decoded twice: keep one
          ready_bytes_ += out[k].texels.size();
          it->second = std::move(out[k]);
          decoding_keys_.erase(batch[k]);
        }
        decoding_ = 0;
      }
      drained_.notify_all();
    }
  } catch (...) {  // not a bad brick (those come back as errors): out of memory
    std::lock_guard<std::mutex> lock(mutex_);
    worker_error_ = "the streaming worker stopped (out of memory?)";
    decoding_ = 0;
    decoding_keys_.clear();
    queue_.clear();
    drained_.notify_all();
  }
}

bool VolumeStream::wait_ready(uint64_t bricks, double timeout_ms) {
  start_worker();
  std::unique_lock<std::mutex> lock(mutex_);
  return drained_.wait_for(lock, std::chrono::duration<double, std::milli>(timeout_ms), [&] {
    return ready_.size() >= bricks || ready_bytes_ >= bytes_in_flight_ || (queue_.empty() && decoding_ == 0);
  });
}

void VolumeStream::start_worker() {
  if (!thread_.joinable()) thread_ = std::thread([this] { worker(); });
}

StreamStep VolumeStream::pump(double slice_ms, uint64_t max_bricks, bool defer_maps) {
  start_worker();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!worker_error_.empty()) throw Error(worker_error_);
  }
  StreamStep step;
  const auto t0 = Clock::now();
  const LevelResidency& fine_now = volume_.drawn();
  std::vector<uint8_t> fine = fine_now.resident;
  // Bricks the plan dropped go first: binds never push the resident set over the budget.
  for (size_t i = 0; i < fine.size(); ++i)
    if (fine[i] && !plan_.plan.resident[i]) fine[i] = 0;
  std::vector<uint8_t> coarse = volume_.stand_in().resident;
  for (size_t i = 0; i < coarse.size() && i < stand_in_target_.size(); ++i)
    if (coarse[i] && !stand_in_target_[i]) coarse[i] = 0;
  const uint32_t coarse_level = plan_.stand_in ? plan_.stand_in->level : ~0u;
  // Take what the workers decoded, up to what the slice allows at the measured rate.
  const uint64_t take = std::min<uint64_t>(max_bricks, std::max<uint64_t>(1, uint64_t(slice_ms * bricks_per_ms_)));
  DecodedBricks batch;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = ready_.begin(); it != ready_.end() && batch.size() < take;) {
      const uint32_t level = key_level(it->first), i = key_brick(it->first);
      const bool wanted = (level == plan_.level && i < fine.size() && plan_.plan.resident[i] && !fine[i]) ||
                          (level == coarse_level && i < coarse.size() && stand_in_target_[i] && !coarse[i]);
      ready_bytes_ -= it->second.texels.size();
      if (wanted) applying_bytes_ += it->second.texels.size(), batch.emplace(it->first, std::move(it->second));
      it = ready_.erase(it);
    }
  }
  // The taken bytes stay counted until the batch is written (see worker()).
  struct Applied {
    VolumeStream& s;
    ~Applied() {
      {
        std::lock_guard<std::mutex> lock(s.mutex_);
        s.applying_bytes_ = 0;
      }
      s.wake_.notify_all();
    }
  } applied{*this};
  std::vector<uint32_t> fine_new, coarse_new;
  for (const auto& [key, b] : batch) {
    if (key_level(key) == plan_.level) fine[key_brick(key)] = 1, fine_new.push_back(key_brick(key));
    else coarse[key_brick(key)] = 1, coarse_new.push_back(key_brick(key));
  }
  if (plan_.stand_in && coarse != volume_.stand_in().resident) {
    const ResidencyStats s = volume_.update(1, coarse, &batch);
    step.stand_in_bound = s.bricks_bound;
    step.stand_in_unbound = s.bricks_unbound;
    account(s, coarse_new, volume_.stand_in().resident, failed_[1], step);
  }
  if (pending_lut_) {  // the new table's stand-in complete (what failed will not come): draw it
    const std::vector<uint8_t>& now = volume_.stand_in().resident;
    bool complete = true;
    for (size_t i = 0; i < stand_in_target_.size() && complete; ++i)
      complete = !stand_in_target_[i] || (i < now.size() && now[i]) || failed_[1][i];
    if (complete) apply_pending_table();
  }
  if (fine != volume_.drawn().resident || lut_dirty_) {
    const ResidencyStats s = volume_.update(0, fine, &batch);
    step.bricks_bound = s.bricks_bound;
    step.bricks_unbound = s.bricks_unbound;
    account(s, fine_new, volume_.drawn().resident, failed_[0], step);
  }
  step.apply_ms = ms_since(t0);
  if (!batch.empty() && step.apply_ms > 0)
    bricks_per_ms_ = std::clamp(0.5 * bricks_per_ms_ + 0.5 * double(batch.size()) / step.apply_ms, 1.0, 1e5);
  // Binds alone leave the old maps safe to draw with: a block they mark occupied had every brick
  // it reads resident, and still has; a block they skip stays skipped (and the LOD map, updated
  // with the ranges, only turns blocks fine whose fine bricks are resident). Unbinds and a new
  // table need the maps rebuilt before the next frame.
  const bool unbound = step.bricks_unbound || step.stand_in_unbound;
  if (step.changed) maps_dirty_ = true;
  if (lut_dirty_ || unbound || (maps_dirty_ && !defer_maps)) step.maps_ms = rebuild_maps(), step.changed = true;
  return step;
}

double VolumeStream::rebuild_maps() {
  if (!maps_dirty_ && !lut_dirty_) return 0.0;
  maps_ = renderer_.set_lut(lut_);
  maps_dirty_ = lut_dirty_ = false;
  return maps_.occupancy_ms + maps_.distance_ms;
}

// What an update did: totals, failures (bricks of `added` that did not become resident could not
// be read: counted once and not retried until a fresh upload).
void VolumeStream::account(const ResidencyStats& s, const std::vector<uint32_t>& added,
                           const std::vector<uint8_t>& resident, std::vector<uint8_t>& failed, StreamStep& step) {
  totals_.add(s);
  step.bricks_failed += s.bricks_failed;
  if (s.bricks_failed && first_error_.empty()) first_error_ = s.first_error;
  for (uint32_t i : added)
    if (!resident[i]) failed[i] = 1;
  step.changed = true;
}


// The renderer holds the chosen level's summaries now, and the cache what re-plans need: the
// plan's own copies go, and so do cache entries of levels and block sizes not chosen.
void VolumeStream::trim_summaries() {
  plan_.summaries = {};
  std::vector<std::pair<uint32_t, unsigned>> keep{{plan_.level, plan_.block}};
  if (plan_.stand_in) {
    keep.push_back({plan_.stand_in->level, plan_.stand_in->summaries.grid.block});
    plan_.stand_in->summaries.ranges = {};
  }
  summaries_.keep_only(keep);
}

void VolumeStream::replan() {
  StreamPlan next = plan_stream(reader_, request_);
  const bool same = next.level == plan_.level && next.block == plan_.block && next.split.images == plan_.split.images &&
                    next.split.slab_depth == plan_.split.slab_depth && bool(next.stand_in) == bool(plan_.stand_in) &&
                    (!next.stand_in || next.stand_in->level == plan_.stand_in->level);
  if (!same) {
    // Uploaded afresh, the stand-in synchronously: complete at once, nothing to hold.
    if (pending_lut_) {
      apply_pending_table();
      next = plan_stream(reader_, request_);
    }
    plan_ = std::move(next);
    start_fresh();
    return;
  }
  plan_ = std::move(next);
  trim_summaries();
  // A pending table whose stand-in could not be held beside the old one is drawn at once.
  if (pending_lut_ && !plan_.holds) apply_pending_table();
  if (!pending_lut_) volume_.set_residency_prefix(request_.prefix);
  stand_in_target_ = plan_.stand_in ? plan_.stand_in->resident : std::vector<uint8_t>{};
  // The next pump re-derives the ranges and LOD map (not for a table still pending: the one drawn
  // keeps its maps, unless a table applied before this re-plan still needs them).
  lut_dirty_ = lut_dirty_ || !pending_lut_;
  queue_missing();
}

void VolumeStream::apply_pending_table() {
  lut_ = std::move(*pending_lut_);
  pending_lut_.reset();
  // The old table's bricks are released at the next pump (the fine plan gets their room back at
  // the next re-plan), so holds never pile up over table changes.
  if (request_.hold_level != ~0u && plan_.stand_in) stand_in_target_ = plan_.stand_in_own;
  request_.hold_level = ~0u;
  request_.hold_bricks.clear();
  volume_.set_residency_prefix(request_.prefix);
  lut_dirty_ = true;
}

void VolumeStream::set_view(const Camera& camera) {
  request_.camera = camera;
  replan();
}

void VolumeStream::set_transfer_function(std::vector<float> lut) {
  // The stand-in bricks of the table drawn stay reserved until the new one's are resident (a
  // second change before that keeps holding the table drawn, not the one in between).
  if (!pending_lut_ && plan_.stand_in) {  // the table drawn: its own bricks, not an earlier hold
    request_.hold_level = plan_.stand_in->level;
    request_.hold_bricks = plan_.stand_in_own;
  }
  pending_lut_ = std::move(lut);
  request_.prefix =
      stream_prefix(*pending_lut_, renderer_.options().skip, uint32_t(std::max<size_t>(1, request_.channels.size())));
  replan();
}

void VolumeStream::stop_worker() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard<std::mutex> lock(mutex_);
  stop_ = false;
  queue_.clear();
  ready_.clear();
  ready_bytes_ = 0;
  decoding_ = 0;
  decoding_keys_.clear();
}

void VolumeStream::set_channels(std::vector<uint32_t> channels, std::vector<float> lut, const ValueMapping& mapping) {
  // The worker decodes by the channel list it started with: it stops, and the next pump starts
  // it again for the new one.
  stop_worker();
  request_.channels = std::move(channels);
  request_.mapping = mapping;
  lut_ = std::move(lut);
  pending_lut_.reset();
  request_.hold_level = ~0u;
  request_.hold_bricks.clear();
  request_.prefix = stream_prefix(lut_, renderer_.options().skip, uint32_t(std::max<size_t>(1, request_.channels.size())));
  summaries_.keep_only({});  // summaries of the old mapping
  lut_dirty_ = maps_dirty_ = false;
  const auto t0 = Clock::now();
  plan_ = plan_stream(reader_, request_);
  timings_.plan_ms = ms_since(t0);
  start_fresh();
}

void VolumeStream::finish() {
  for (int idle = 0;;) {
    wait_ready(1, 100.0);
    pump(1e9);
    if (progress().complete()) return;
    bool drained;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      drained = queue_.empty() && decoding_ == 0 && ready_.empty();
    }
    // Pending bricks that nobody is decoding: queue them again once, then it is a bug, not a hang.
    if (drained && ++idle == 1) queue_missing();
    else if (drained) throw Error("internal error: the stream has pending bricks that are not queued");
    else idle = 0;
  }
}

StreamProgress VolumeStream::progress() const {
  StreamProgress p;
  const LevelResidency& fine = volume_.drawn();
  const LevelResidency& coarse = volume_.stand_in();
  p.level = plan_.level;
  p.has_stand_in = bool(plan_.stand_in);
  p.stand_in_level = plan_.stand_in ? plan_.stand_in->level : 0;
  for (size_t i = 0; i < fine.resident.size(); ++i) {
    p.bricks_planned += plan_.plan.resident[i];
    p.bricks_resident += fine.resident[i];
    p.bricks_pending += plan_.plan.resident[i] && !fine.resident[i] && !failed_[0][i];
  }
  if (plan_.stand_in)
    for (size_t i = 0; i < coarse.resident.size(); ++i) {
      p.stand_in_bricks += coarse.resident[i];
      // A stand-in brick that failed is unbound again: it is not pending any more.
      p.bricks_pending += i < stand_in_target_.size() && stand_in_target_[i] && !coarse.resident[i] &&
                          !failed_[1][i];
    }
  // Each brick that could not be read, once (the masks of this upload).
  p.bricks_failed = uint64_t(std::count(failed_[0].begin(), failed_[0].end(), uint8_t(1))) +
                    uint64_t(std::count(failed_[1].begin(), failed_[1].end(), uint8_t(1)));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    p.bytes_in_flight = ready_bytes_;
  }
  const std::vector<uint8_t>& lod = volume_.lod_map();
  p.blocks_coarse = uint64_t(std::count(lod.begin(), lod.end(), uint8_t(1)));
  p.blocks_fine = renderer_.grid().block_count() - p.blocks_coarse;
  p.bytes_resident = volume_.resident_bytes();
  p.budget_bytes = request_.budget_bytes;
  p.overhead_bytes = plan_.overhead_bytes;
  p.blocks_uncovered = volume_.uncovered_blocks();
  p.table_pending = pending_lut_.has_value();
  return p;
}

}  // namespace sparsecast
