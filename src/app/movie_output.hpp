#pragma once
// Where `movie` puts its frames (issue 33): a video file (io/video_writer) or a PNG sequence
// (DIR/%05d.png), written by a thread of its own from a bounded queue, so that encoding overlaps
// the rendering of the next frames and memory stays at most kQueuedFrames images.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "core/image.hpp"
#include "io/video_writer.hpp"

namespace sparsecast::app {

// A PNG sequence's name pattern: one printf conversion %d or %0Nd (N <= 9), no other '%' but
// "%%", ending in ".png". Throws Error otherwise; frame_name fills it in.
bool is_png_pattern(const std::string& path);  // contains '%' and ends in .png (then checked)
void check_png_pattern(const std::string& pattern);
std::string frame_name(const std::string& pattern, uint64_t k);

class MovieOutput {
 public:
  static constexpr size_t kQueuedFrames = 4;
  // `path`: a .mp4 / .webm file or a PNG pattern; the video's options are checked here.
  MovieOutput(const std::string& path, const VideoOptions& options);
  ~MovieOutput();  // without finish(): the writer stops, a video's temporary is removed
  MovieOutput(const MovieOutput&) = delete;
  MovieOutput& operator=(const MovieOutput&) = delete;
  // Queues the next frame; waits while kQueuedFrames are queued. Rethrows the writer's error.
  void push(ImageRGBA image);
  // Writes what is queued, ends the video and renames it into place; rethrows the writer's error.
  void finish();
  double waited_s() const { return waited_s_; }    // time push() waited for room in the queue
  double writer_busy_s() const { return busy_s_; } // time the writer thread spent encoding/writing

 private:
  void run();
  std::string path_;
  std::unique_ptr<VideoWriter> video_;  // empty: a PNG sequence
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<ImageRGBA> queue_;
  bool closing_ = false, busy_ = false;
  std::exception_ptr error_;
  uint64_t written_ = 0;
  double waited_s_ = 0, busy_s_ = 0;
  std::thread thread_;
};

}  // namespace sparsecast::app
