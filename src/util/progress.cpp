#include "util/progress.hpp"

#include <unistd.h>

#include <cstdio>
#include <utility>

namespace sparsecast {

ProgressLine::ProgressLine(std::string label, double total_bytes, Options options)
    : label_(std::move(label)), total_bytes_(total_bytes), options_(options), tty_(::isatty(STDERR_FILENO)) {}

ProgressLine::~ProgressLine() { finish(); }

void ProgressLine::finish() {
  if (shown_) std::fprintf(stderr, "\n");
  shown_ = false;
}

double ProgressLine::seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void ProgressLine::update(uint64_t done, uint64_t total) {
  const double s = seconds();
  if (s < options_.delay_s && last_ < 0) return;  // a short job (finished before the delay) stays silent
  const double fraction = total ? double(done) / double(total) : 1.0;
  const double mbps = s > 0 ? fraction * total_bytes_ / options_.rate_scale / s : 0.0;
  const double eta = fraction > 0 ? s * (1 - fraction) / fraction : 0.0;
  const int percent = int(100 * fraction);
  if (tty_) {
    if (percent != last_ || done == total) {
      std::fprintf(stderr, "\r%s: %3d%% %8.1f %s  ETA %6.1f s ", label_.c_str(), percent, mbps, options_.rate_unit.c_str(), eta);
      shown_ = true;
    }
  } else if (options_.tenths ? (percent / 10 != last_ / 10 || done == total) : done == total) {
    std::fprintf(stderr, "%s: %d%% (%llu of %llu %s, %.1f %s, %.1f s left)\n", label_.c_str(), percent, (unsigned long long)done,
                 (unsigned long long)total, options_.unit.c_str(), mbps, options_.rate_unit.c_str(), eta);
  }
  last_ = percent;
}

}  // namespace sparsecast
