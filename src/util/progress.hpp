#pragma once
// The progress line of a long job on stderr (convert, export, a dense load): on a terminal one
// line rewritten in place with the percentage, the rate and the time left; otherwise a line per
// tenth (or, quiet, only the last), so that a log stays short and a failure's stderr stays its one
// error line.
#include <chrono>
#include <cstdint>
#include <string>
#include <utility>

namespace sparsecast {

class ProgressLine {
 public:
  struct Options {
    bool tenths = true;      // not a terminal: a line per tenth (false: only the final line)
    double delay_s = 0.0;    // nothing shown before this many seconds (short jobs stay silent)
    std::string unit = "slices";  // what update() counts, named on the lines of a log
    // The rate shown: total_bytes' share per second divided by rate_scale, named rate_unit
    // (a movie: total_bytes = frames, scale 1, "frames/s").
    double rate_scale = 1e6;
    std::string rate_unit = "MB/s";
  };
  // `label` starts every line ("convert"); `total_bytes` is what the rate is a share of.
  ProgressLine(std::string label, double total_bytes, Options options);
  ProgressLine(std::string label, double total_bytes) : ProgressLine(std::move(label), total_bytes, Options{}) {}
  ~ProgressLine();
  // `done` of `total` units (slices, bytes) are finished.
  void update(uint64_t done, uint64_t total);
  double seconds() const;
  // Ends the terminal line (a newline) where one was drawn; the destructor calls it.
  void finish();

 private:
  std::string label_;
  double total_bytes_;
  Options options_;
  bool tty_;
  bool shown_ = false;  // the terminal line was drawn (ended with a newline when destroyed)
  int last_ = -1;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

}  // namespace sparsecast
