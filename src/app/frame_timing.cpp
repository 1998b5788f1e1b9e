#include "app/frame_timing.hpp"

#include <algorithm>
#include <string>

#include "util/error.hpp"

namespace sparsecast::app {

void check_count(uint64_t value, uint64_t max, const char* option) {
  if (value > max)
    throw Error(std::string(option) + " " + std::to_string(value) + " is more than the maximum " + std::to_string(max));
}

std::vector<double> time_frames_batched(VolumeRenderer& renderer, const ViewRays& rays, const RenderSettings& s,
                                        uint64_t frames) {
  check_count(frames, kMaxFrames, "--frames");
  std::vector<double> ms;
  ms.reserve(frames);
  for (uint64_t done = 0; done < frames;) {
    const unsigned batch = unsigned(std::min<uint64_t>(kFramesPerBatch, frames - done));
    const std::vector<double> part = renderer.time_frames(rays, s, batch);
    ms.insert(ms.end(), part.begin(), part.end());
    done += batch;
  }
  return ms;
}

}  // namespace sparsecast::app
