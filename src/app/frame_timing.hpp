#pragma once
// Timed frames and the bounds on the counts a user gives (frames, views, batches).
#include <cstdint>
#include <vector>

#include "render/volume_renderer.hpp"

namespace sparsecast::app {

// The most frames one run times (render, bench, sweep, stream --frames): each keeps a few doubles
// (its times, and its entry of the stats JSON's frame_ms), so 100,000 frames are a few MB.
constexpr uint64_t kMaxFrames = 100000;
// --views (and --tf-changes, at most --views). --progressive batches: at most one per needed
// brick is used (each keeps a line of the stats), so a million only bounds the option's text.
constexpr uint64_t kMaxViews = kMaxFrames;
constexpr uint64_t kMaxBatches = 1000000;

// Throws Error "OPTION N is more than the maximum MAX" (a count of 0 is the caller's to refuse).
void check_count(uint64_t value, uint64_t max, const char* option);

// VolumeRenderer::time_frames in batches of at most kFramesPerBatch: one command buffer holds
// a batch's frames back to back (each batch after its own warm-up frame), so the memory of the
// recorded commands (about 14 KiB a frame on lavapipe) is bounded by one batch, not by N.
constexpr unsigned kFramesPerBatch = 256;
std::vector<double> time_frames_batched(VolumeRenderer& renderer, const ViewRays& rays, const RenderSettings& s,
                                        uint64_t frames);

}  // namespace sparsecast::app
