#include "app/movie_output.hpp"

#include <chrono>
#include <cstdio>

#include "util/error.hpp"

namespace sparsecast::app {

bool is_png_pattern(const std::string& path) {
  return path.find('%') != std::string::npos && path.size() > 4 && path.compare(path.size() - 4, 4, ".png") == 0;
}

void check_png_pattern(const std::string& p) {
  // The pattern is filled in by frame_name, never handed to printf: only this syntax is known.
  unsigned conversions = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i] != '%') continue;
    if (i + 1 < p.size() && p[i + 1] == '%') {
      ++i;
      continue;
    }
    size_t j = i + 1;
    if (j < p.size() && p[j] == '0') ++j;
    if (j < p.size() && p[j] >= '1' && p[j] <= '9') ++j;
    if (j >= p.size() || p[j] != 'd')
      throw Error("PNG sequence '" + p + "': the frame number is written %d or %0Nd (N 1..9), e.g. frames/%05d.png");
    ++conversions;
    i = j;
  }
  if (conversions != 1) throw Error("PNG sequence '" + p + "' needs exactly one %d or %0Nd for the frame number");
}

std::string frame_name(const std::string& p, uint64_t k) {
  std::string out;
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i] != '%') {
      out += p[i];
      continue;
    }
    if (p[i + 1] == '%') {
      out += '%';
      ++i;
      continue;
    }
    size_t j = i + 1;
    const bool zero = p[j] == '0';
    if (zero) ++j;
    unsigned width = 0;
    if (p[j] >= '1' && p[j] <= '9') width = unsigned(p[j++] - '0');
    std::string number = std::to_string(k);
    if (number.size() < width) number.insert(0, width - number.size(), zero ? '0' : ' ');
    out += number;
    i = j;  // at the 'd' (check_png_pattern made sure)
  }
  return out;
}

MovieOutput::MovieOutput(const std::string& path, const VideoOptions& options) : path_(path) {
  VideoCodec codec;
  if (video_codec_for(path, codec)) {
    video_ = std::make_unique<VideoWriter>(path, codec, options);
  } else {
    check_png_pattern(path);
  }
  thread_ = std::thread([this] { run(); });
}

MovieOutput::~MovieOutput() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closing_ = true;
    queue_.clear();  // an error or an interrupted movie: nothing more is written
  }
  changed_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void MovieOutput::run() {
  for (;;) {
    ImageRGBA image;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [&] { return closing_ || !queue_.empty(); });
      if (queue_.empty()) return;  // closing with nothing left
      image = std::move(queue_.front());
      queue_.pop_front();
      busy_ = true;
    }
    changed_.notify_all();
    const auto t0 = std::chrono::steady_clock::now();
    try {
      if (video_) video_->add_frame(image);
      else write_png(image, frame_name(path_, written_));
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      error_ = std::current_exception();
      queue_.clear();
      busy_ = false;
      changed_.notify_all();
      return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    busy_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ++written_;
    busy_ = false;
    changed_.notify_all();
  }
}

void MovieOutput::push(ImageRGBA image) {
  const auto t0 = std::chrono::steady_clock::now();
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait(lock, [&] { return error_ || queue_.size() < kQueuedFrames; });
  waited_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (error_) std::rethrow_exception(error_);
  queue_.push_back(std::move(image));
  lock.unlock();
  changed_.notify_all();
}

void MovieOutput::finish() {
  {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return error_ || (queue_.empty() && !busy_); });
    closing_ = true;
  }
  changed_.notify_all();
  thread_.join();
  if (error_) std::rethrow_exception(error_);
  if (video_) video_->finish();
}

}  // namespace sparsecast::app
