// `sparsecast stream`: the streaming engine driven as a viewer drives it (issue 12). A camera
// path of N views with M transfer-function changes over F frames; every frame pumps the engine
// for a time slice and draws with what is resident. Checks and prints what a viewer depends on:
// each re-plan binds and unbinds exactly the difference, no brick is read from the file inside
// the frame loop, resident bytes stay within the budget, RSS stays flat after warm-up, no
// validation error, and at the end every resident page holds its brick's bytes.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "app/report.hpp"
#include "io/input.hpp"
#include "io/slab_source.hpp"
#include "scene/scene_options.hpp"
#include "scene/scene_renderer.hpp"
#include "util/error.hpp"
#include "render/volume_renderer.hpp"
#include "stream/volume_stream.hpp"

namespace sparsecast::app {
namespace {

constexpr double kMaxSliceMs = 1000;

struct StreamOptions {
  SceneArgs scene;
  std::string json;
  unsigned views = 200, tf_changes = 50, frames = 2000, seed = 1, verify_pages = ~0u;
  double slice_ms = 8.0;
};

uint64_t rss_bytes() {
  const nlohmann::json m = host_memory_json();
  return m.contains("VmRSS_bytes") ? m["VmRSS_bytes"].get<uint64_t>() : 0;
}

uint64_t only_in(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {  // |a \ b|
  uint64_t n = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) n += a[i] && !b[i];
  return n;
}

void run_stream(const StreamOptions& o) {
  if (o.views == 0 || o.frames < o.views) throw Error("--frames must be at least --views (and --views at least 1)");
  if (o.tf_changes > o.views) throw Error("--tf-changes must be at most --views");
  check_count(o.frames, kMaxFrames, "--frames");  // three doubles a frame are kept (times, gaps, pumps)
  check_count(o.views, kMaxViews, "--views");
  // A slice is the pump's time per frame: finite, and at most a second (a frame that waits longer
  // is no longer interactive; inf would never return from the first pump).
  if (!(o.slice_ms > 0 && o.slice_ms <= kMaxSliceMs))
    throw Error("--slice-ms must be a positive number of milliseconds, at most " + std::to_string(int(kMaxSliceMs)));
  SceneDesc desc = o.scene.desc();
  if (desc.residency.mode == ResidencyMode::Dense) throw Error("stream needs --residency sparse or auto");
  desc.residency.mode = ResidencyMode::Sparse;
  // The engine measured streams a brick file's bricks; any other input is named with its convert.
  // An OME-Zarr group or Zarr array is streamed in place (its index, convert/zarr_index.hpp).
  if (!desc.volume.path.empty() && !is_zarr_path(desc.volume.path)) require_brick_file(desc.volume.path, "stream");
  Scene scene = load_scene(desc, {o.json});
  if (!scene.reader) throw Error("stream needs a brick file (.scv): convert the volume first");
  scene.progressive = 1;  // frames draw while bricks arrive
  SceneRenderer gpu(scene);
  VolumeRenderer& renderer = gpu.renderer;
  VolumeStream& stream = *gpu.stream;
  const RenderSettings& settings = gpu.settings;
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Camera base = scene.camera;
  const double radius = length(base.eye - base.at);
  const double lo = scene.lo, hi = scene.hi;

  struct Interval {  // one plan: from a re-plan to the next
    std::vector<uint8_t> fine0, coarse0;
    ResidencyStats totals0;
    uint64_t fresh0 = 0;
  } iv;
  auto snapshot = [&] {
    iv.fine0 = stream.volume().drawn().resident;
    iv.coarse0 = stream.volume().stand_in().resident;
    iv.totals0 = stream.totals();
    iv.fresh0 = stream.fresh_uploads();
  };
  uint64_t intervals = 0, intervals_exact = 0, intervals_fresh = 0;
  uint64_t over_budget_frames = 0, uncovered_frames = 0, held_table_frames = 0;
  std::string first_mismatch;
  auto close_interval = [&] {
    const auto& f1 = stream.volume().drawn().resident;
    const auto& c1 = stream.volume().stand_in().resident;
    const ResidencyStats& t = stream.totals();
    if (stream.fresh_uploads() != iv.fresh0 || f1.size() != iv.fine0.size() || c1.size() != iv.coarse0.size()) {
      ++intervals_fresh;  // the level or stand-in changed: uploaded afresh
      return;
    }
    ++intervals;
    const uint64_t bound = t.bricks_bound - iv.totals0.bricks_bound, unbound = t.bricks_unbound - iv.totals0.bricks_unbound;
    const uint64_t want_bound = only_in(f1, iv.fine0) + only_in(c1, iv.coarse0);
    const uint64_t want_unbound = only_in(iv.fine0, f1) + only_in(iv.coarse0, c1);
    if (bound == want_bound && unbound == want_unbound) {
      ++intervals_exact;
    } else if (first_mismatch.empty()) {
      first_mismatch = "bound " + std::to_string(bound) + " (difference " + std::to_string(want_bound) + "), unbound " +
                       std::to_string(unbound) + " (difference " + std::to_string(want_unbound) + ")";
    }
  };

  const unsigned per_view = o.frames / o.views;
  std::vector<double> frame_ms, gap_ms, pump_ms, replan_ms{0.0};
  std::vector<uint64_t> rss;
  uint64_t tf_changes = 0, frames_done = 0;
  double first_frame_since_start_ms = 0;  // the stand-in's frame, from exec (the first image)
  auto last_end = std::chrono::steady_clock::now();
  snapshot();
  const auto t_start = std::chrono::steady_clock::now();
  for (unsigned v = 0; v < o.views; ++v) {
    if (v > 0) {
      const auto tr = std::chrono::steady_clock::now();
      close_interval();
      snapshot();
      if (uint64_t(v + 1) * o.tf_changes / o.views != uint64_t(v) * o.tf_changes / o.views) {
        // A ramp somewhere over the value range (a user dragging the window).
        const double a = lo + (hi - lo) * (0.1 + 0.5 * unit(rng)), w = (hi - lo) * (0.1 + 0.4 * unit(rng));
        const TransferFunction tf = TransferFunction::ramp(a, std::min(hi, a + w));
        // Several channels streamed: the same ramp for each drawn channel (one table each).
        const std::vector<float> one = build_lut(tf, scene.mapping, shader::kLutSize);
        std::vector<float> lut;
        for (uint32_t c = 0; c < stream.volume().drawn_channels(); ++c) lut.insert(lut.end(), one.begin(), one.end());
        stream.set_transfer_function(std::move(lut));
        ++tf_changes;
      }
      // An orbit step with a random wobble: azimuth advances, elevation wanders.
      const double az = 2.0 * M_PI * double(v) / double(o.views) + 0.3 * (unit(rng) - 0.5);
      const double el = 0.6 * (unit(rng) - 0.5);
      Camera c = base;
      c.eye = base.at + Vec3{std::cos(az) * std::cos(el), std::sin(el), std::sin(az) * std::cos(el)} * radius;
      c.up = {0, -1, 0};
      stream.set_view(c);
      replan_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - tr).count());
    }
    for (unsigned k = 0; k < per_view; ++k) {
      const auto t0 = std::chrono::steady_clock::now();
      stream.pump(o.slice_ms);
      const auto t1 = std::chrono::steady_clock::now();
      renderer.render(stream.rays(), settings);
      const auto t2 = std::chrono::steady_clock::now();
      pump_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      frame_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
      gap_ms.push_back(std::chrono::duration<double, std::milli>(t2 - last_end).count());
      last_end = t2;
      if (frames_done++ == 0) first_frame_since_start_ms = ms_since_process_start();
      const StreamProgress p = stream.progress();
      over_budget_frames += p.bytes_resident + p.overhead_bytes > p.budget_bytes;
      uncovered_frames += p.blocks_uncovered > 0 && p.bricks_failed == 0;
      held_table_frames += p.table_pending;  // drawn with the previous table, complete
    }
    rss.push_back(rss_bytes());
  }
  stream.finish();
  close_interval();
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();

  // Every resident page against its brick in the file.
  uint64_t pages_checked = 0, pages_wrong = 0;
  // The pages are read grouped by chunk (below): one decoded chunk at a time is all the check
  // needs, so the in-place reader's cache of decoded chunks (a quarter of the budget) is let go
  // rather than refilled beside the resident pages.
  scene.reader->set_chunk_cache_bytes(0);
  for (int coarse = 0; coarse < 2; ++coarse) {
    const LevelResidency& lv = coarse ? stream.volume().stand_in() : stream.volume().drawn();
    // The bricks of one group (an in-place index's chunk) one after the other, and a remote
    // store's chunks fetched ahead through its pool: one read per chunk, not a round trip a brick.
    std::vector<uint32_t> pages;
    for (uint32_t i = 0; i < lv.resident.size() && pages.size() < o.verify_pages - pages_checked; ++i)
      if (lv.resident[i]) pages.push_back(i);
    std::stable_sort(pages.begin(), pages.end(), [&](uint32_t a, uint32_t b) {
      return scene.reader->brick_group(lv.level, a) < scene.reader->brick_group(lv.level, b);
    });
    std::vector<std::pair<uint32_t, uint32_t>> ahead;
    for (uint32_t i : pages) ahead.emplace_back(lv.level, i);
    scene.reader->prefetch_bricks(ahead);
    for (uint32_t i : pages) {
      const auto decoded = decode_brick(*scene.reader, lv.level, i, stream.volume().channels());  // a brick slot (several channels)
      pages_wrong += stream.volume().read_resident_brick(coarse, i) != decoded.texels;
      ++pages_checked;
    }
  }
  // RSS after warm-up (the first tenth of the views): its spread around the median.
  std::vector<uint64_t> warm(rss.begin() + std::min<size_t>(rss.size() - 1, rss.size() / 10), rss.end());
  std::sort(warm.begin(), warm.end());
  const double rss_median = double(warm[warm.size() / 2]);
  const double rss_low = double(warm.front()) / rss_median - 1.0, rss_high = double(warm.back()) / rss_median - 1.0;
  const StreamProgress end = stream.progress();
  warn_failed_bricks(end.bricks_failed, stream.first_error());  // as render does: a warning, exit 0
  const uint32_t validation_errors = gpu.context.validation_errors();
  nlohmann::json j = {
      {"device", gpu.context.device_name()},
      {"volume", scene.input},
      {"width", settings.width},
      {"height", settings.height},
      {"views", o.views},
      {"tf_changes", tf_changes},
      {"frames", frames_done},
      {"slice_ms", o.slice_ms},
      {"wall_s", wall_s},
      {"setup_ms", gpu.setup_ms},  // device, plan, stand-in upload and maps (before the first frame)
      {"first_frame_since_process_start_ms", first_frame_since_start_ms},
      {"frame_ms_median", median(frame_ms)},
      {"frame_ms_max", *std::max_element(frame_ms.begin(), frame_ms.end())},
      {"pump_ms_median", median(pump_ms)},
      {"pump_ms_max", *std::max_element(pump_ms.begin(), pump_ms.end())},
      {"replan_ms_median", median(replan_ms)},
      {"replan_ms_max", *std::max_element(replan_ms.begin(), replan_ms.end())},
      {"gap_ms_median", median(gap_ms)},
      {"gap_ms_max", *std::max_element(gap_ms.begin(), gap_ms.end())},
      {"bricks_read_in_frame_loop", stream.volume().synchronous_reads()},
      {"replans_checked", intervals},
      {"replans_exact_difference", intervals_exact},
      {"replans_uploaded_afresh", intervals_fresh},
      {"first_mismatch", first_mismatch},
      {"frames_over_budget", over_budget_frames},
      {"frames_with_uncovered_blocks", uncovered_frames},
      {"frames_with_previous_table", held_table_frames},
      {"bricks_bound", stream.totals().bricks_bound},
      {"bricks_unbound", stream.totals().bricks_unbound},
      {"bricks_failed", end.bricks_failed},
      {"pages_checked", pages_checked},
      {"pages_wrong", pages_wrong},
      {"rss_median_bytes", rss_median},
      {"rss_after_warmup_low", rss_low},
      {"rss_after_warmup_high", rss_high},
      {"validation_enabled", gpu.context.validation_enabled()},
      {"validation_errors", validation_errors},
      {"budget_bytes", end.budget_bytes},
      {"bytes_resident_end", end.bytes_resident},
      {"block", gpu.block},
      {"level", end.level},
      {"stand_in_level", end.has_stand_in ? nlohmann::json(end.stand_in_level) : nlohmann::json(nullptr)},
      {"residency_note", gpu.residency_note}};
  std::printf("stream: %llu frames, %u views, %llu table changes in %.1f s; frame %.1f ms median, largest gap %.1f ms "
              "(pump %.1f ms max); %llu of %llu re-plans bound and unbound exactly the difference (%llu uploaded "
              "afresh); %llu bricks read inside the frame loop; %llu of %llu pages hold their brick; RSS %+.1f%% .. "
              "%+.1f%% of the median after warm-up; %u validation errors; %llu frames with uncovered blocks, %llu drawn "
              "with the previous table while the new one's stand-in streamed in\n",
              (unsigned long long)frames_done, o.views, (unsigned long long)tf_changes, wall_s, median(frame_ms),
              j["gap_ms_max"].get<double>(), j["pump_ms_max"].get<double>(), (unsigned long long)intervals_exact,
              (unsigned long long)intervals, (unsigned long long)intervals_fresh,
              (unsigned long long)stream.volume().synchronous_reads(), (unsigned long long)(pages_checked - pages_wrong),
              (unsigned long long)pages_checked, 100 * rss_low, 100 * rss_high, validation_errors,
              (unsigned long long)uncovered_frames, (unsigned long long)held_table_frames);
  if (!o.json.empty()) write_text_file(o.json, json_text(j));
  if (pages_wrong || intervals_exact != intervals || over_budget_frames || validation_errors)
    throw Error("stream: a check failed (see the line above)");
}

}  // namespace

void add_stream_command(CLI::App& app) {
  auto o = std::make_shared<StreamOptions>();
  CLI::App* cmd = app.add_subcommand(
      "stream", "Drive the streaming engine along a camera path with transfer-function changes, as a viewer would, "
                "and check and time it");
  add_scene_options(*cmd, o->scene);
  cmd->add_option("--views", o->views, "Camera positions along the path")->capture_default_str();
  cmd->add_option("--tf-changes", o->tf_changes, "Transfer-function changes along the path")->capture_default_str();
  cmd->add_option("--frames", o->frames, "Frames in all (spread evenly over the views)")->capture_default_str();
  cmd->add_option("--slice-ms", o->slice_ms, "Time per frame for binding and writing bricks")->capture_default_str();
  cmd->add_option("--seed", o->seed, "Random seed of the path")->capture_default_str();
  cmd->add_option("--verify-pages", o->verify_pages, "Resident pages read back and compared at the end (default all)");
  cmd->add_option("--json", o->json, "Write the figures as JSON");
  cmd->callback([o] { run_stream(*o); });
}

}  // namespace sparsecast::app
