#pragma once
// The streaming engine (issue 12): bricks flow from the file to the device while frames are
// drawn. A worker thread reads, CRC-checks and decompresses the planned bricks (TBB, in priority
// order, at most kBytesInFlight ahead); between frames pump() binds and writes what is ready
// within a time slice and rebuilds the maps, so a frame never waits on I/O. set_view and
// set_transfer_function re-plan (plan_stream) and bind and unbind exactly the difference.
//
//   VolumeStream stream(renderer, reader, request, lut);   // the stand-in is resident: complete
//   while (!stream.progress().complete()) { stream.pump(8.0); renderer.render(stream.rays(), s); }
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_set>
#include <vector>

#include "render/volume_renderer.hpp"
#include "stream/sparse_volume.hpp"
#include "stream/stream_plan.hpp"

namespace sparsecast {

struct StreamProgress {
  uint32_t level = 0, stand_in_level = 0;
  bool has_stand_in = false;
  uint64_t bricks_planned = 0;    // bricks of the level drawn that the plan keeps resident
  uint64_t bricks_resident = 0;   // of them, bound and written
  uint64_t bricks_pending = 0;    // planned, not yet resident (queued, decoding or decoded)
  uint64_t bricks_failed = 0;     // could not be read (counted once per brick)
  uint64_t bytes_in_flight = 0;   // decoded, waiting for pump()
  uint64_t stand_in_bricks = 0;   // resident bricks of the stand-in
  uint64_t blocks_fine = 0, blocks_coarse = 0;  // the level mix over the renderer's blocks
  uint64_t bytes_resident = 0, budget_bytes = 0, overhead_bytes = 0;
  uint64_t blocks_uncovered = 0;  // occupied blocks drawn by no level: 0 unless bricks failed, or a
                                  // table was drawn before its stand-in (no room to hold the old one)
  bool table_pending = false;     // a table was set and is not drawn yet (its stand-in streams in)
  bool complete() const { return bricks_pending == 0; }
};

// What one pump() did.
struct StreamStep {
  uint64_t bricks_bound = 0, bricks_unbound = 0, bricks_failed = 0;
  uint64_t stand_in_bound = 0, stand_in_unbound = 0;
  double apply_ms = 0, maps_ms = 0;  // binding + writing; map rebuild
  bool changed = false;
};

class VolumeStream {
 public:
  // Plans (request.progressive is forced on: frames start from the stand-in), uploads the
  // stand-in synchronously (the first image is complete), builds the maps, starts the worker.
  VolumeStream(VolumeRenderer& renderer, const ScvReader& reader, StreamRequest request, std::vector<float> lut);
  ~VolumeStream();
  VolumeStream(const VolumeStream&) = delete;
  VolumeStream& operator=(const VolumeStream&) = delete;

  // Re-plan for a new camera or table. When the level drawn, its block size or the stand-in level
  // stays, only the difference is bound and unbound (at the next pumps); otherwise the volume is
  // uploaded afresh (the stand-in synchronously).
  // A new table is drawn from the first pump at which its stand-in is resident (until then frames
  // show the old table, complete: its stand-in bricks stay reserved beside the new ones, when the
  // budget holds both; otherwise it is drawn at once and blocks fill in as their bricks arrive).
  void set_view(const Camera& camera);
  void set_transfer_function(std::vector<float> lut);
  // Another set of the file's channels drawn (issue 28; StreamRequest::channels), with one table
  // per channel in `lut` and the value mapping they share: the same engine (its budget, camera and
  // block size as asked) re-plans and uploads afresh, since the images stack exactly the channels
  // drawn; a channel shown now is streamed in by the next pumps, a hidden one's pages are freed.
  void set_channels(std::vector<uint32_t> channels, std::vector<float> lut, const ValueMapping& mapping);
  const std::vector<uint32_t>& channels() const { return request_.channels; }

  // Applies decoded bricks for at most ~slice_ms (at least one batch when any is ready), unbinds
  // bricks the plan dropped, rebuilds the maps when anything changed. Never reads the file for
  // the level drawn; stand-in changes after a re-plan are decoded ahead the same way.
  // `max_bricks`: at most this many bricks in this step (batches of a fixed size). `defer_maps`:
  // when the step only bound bricks, leave the map rebuild to a later pump or rebuild_maps() (the
  // old maps stay safe to draw with; see pump).
  StreamStep pump(double slice_ms, uint64_t max_bricks = ~0ull, bool defer_maps = false);
  // Rebuilds the occupancy and distance maps if a deferred pump left them behind (ms taken).
  double rebuild_maps();
  // Waits up to timeout_ms until at least `bricks` are decoded (or the backlog is full, or
  // nothing more will be);
  // false on time-out. Never needed before a frame: pump() takes what is there.
  bool wait_ready(uint64_t bricks, double timeout_ms);
  // Waits (for tests and one-shot renders) until everything planned is resident or failed.
  void finish();
  const std::string& first_error() const { return first_error_; }
  // Uploads from scratch (the first, and re-plans that changed the level, block size or stand-in).
  uint64_t fresh_uploads() const { return fresh_uploads_; }
  // Start-up: planning (block summaries, needed bricks, stand-in choice) and the stand-in's
  // upload with the first maps.
  struct Timings {
    double plan_ms = 0, start_ms = 0;
  };
  const Timings& timings() const { return timings_; }
  // Everything bound, unbound and uploaded so far (both levels), and the last map build.
  const ResidencyStats& totals() const { return totals_; }
  const MapBuildTimes& last_maps() const { return maps_; }
  // The residency the engine keeps: resident sets, LOD map, resident bytes, pages read back.
  const SparseVolume& volume() const { return volume_; }

  // Counts over every brick and block (milliseconds on a large volume): once a frame at most.
  StreamProgress progress() const;
  bool table_pending() const { return pending_lut_.has_value(); }  // progress().table_pending, cheaply
  const StreamPlan& plan() const { return plan_; }
  const ViewRays& rays() const { return plan_.rays; }
  // Another camera in the texel space of the level drawn, as plan_stream makes rays() (a level-l
  // voxel is 2^l voxels of level 0): frames drawn while the camera moves, before set_view re-plans.
  // The image stays complete (every occupied block has a resident level whatever the view); only
  // the priority of the fine bricks follows the planned camera.
  ViewRays rays_for(const Camera& camera, unsigned width, unsigned height) const {
    return make_view_rays(camera, request_.spacing * double(1u << plan_.level), width, height);
  }
  const std::vector<float>& lut() const { return lut_; }
  // Fine bricks in the order the worker decodes them (the plan's priority).
  const std::vector<uint32_t>& order() const { return plan_.plan.order; }

  // The largest decoded backlog (the worker pauses there); 1/16 of the budget below 2 GiB.
  static constexpr uint64_t kBytesInFlight = 128ull << 20;

 private:
  void replan();
  void apply_pending_table();         // the pending table becomes the one drawn
  void start_fresh();                 // SparseVolume::upload with the stand-in, nothing fine
  void queue_missing();               // (re)fills the worker's queue from the plan
  void worker();
  void start_worker();
  void stop_worker();  // joins it and drops its queue and backlog
  void trim_summaries();
  void account(const ResidencyStats& s, const std::vector<uint32_t>& added, const std::vector<uint8_t>& resident,
               std::vector<uint8_t>& failed, StreamStep& step);
  Timings timings_;
  SummaryCache summaries_;  // re-plans read no summaries from the file
  ResidencyStats totals_;
  MapBuildTimes maps_;

  VolumeRenderer& renderer_;
  const ScvReader& reader_;
  SparseVolume volume_;
  StreamRequest request_;
  std::vector<float> lut_;                  // the table drawn
  std::optional<std::vector<float>> pending_lut_;  // set, drawn once its stand-in is resident
  StreamPlan plan_;
  std::vector<uint8_t> stand_in_target_;  // the stand-in's planned bricks
  uint64_t fresh_uploads_ = 0;
  // Per resident level (0: the level drawn, 1: the stand-in), bricks that could not be read (not
  // retried until a fresh upload).
  std::vector<uint8_t> failed_[2];
  std::string first_error_;
  bool lut_dirty_ = false;               // a new table: ranges, LOD map and maps to re-derive
  bool maps_dirty_ = false;              // bricks bound since the maps were built
  double bricks_per_ms_ = 50.0;          // measured apply rate, for the time slice

  // Shared with the worker.
  mutable std::mutex mutex_;
  std::condition_variable wake_, drained_;
  std::deque<uint64_t> queue_;           // brick keys to decode, highest priority first
  DecodedBricks ready_;
  uint64_t ready_bytes_ = 0;
  uint64_t decoding_ = 0;                // taken from the queue, not yet in ready_
  std::unordered_set<uint64_t> decoding_keys_;  // which
  uint64_t applying_bytes_ = 0;          // taken by pump(), being written
  uint64_t bytes_in_flight_ = kBytesInFlight;  // counted in the budget (StreamRequest::host_reserve_bytes)
  uint64_t page_bytes_ = 1;
  bool stop_ = false;
  std::string worker_error_;             // set when the worker stops; pump() throws it
  std::thread thread_;
};

}  // namespace sparsecast
