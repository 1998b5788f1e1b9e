#include "app/cli_common.hpp"

#include <time.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>

#include "core/error.hpp"

namespace sparsecast::app {
namespace {

bool parse_double(const std::string& text, double& out) {
  if (text.empty()) return false;
  char* end = nullptr;
  out = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && std::isfinite(out);
}

}  // namespace

double ms_since_process_start() {
  std::FILE* f = std::fopen("/proc/self/stat", "r");
  if (!f) return -1;
  char buffer[1024];
  const size_t n = std::fread(buffer, 1, sizeof buffer - 1, f);
  std::fclose(f);
  buffer[n] = 0;
  // Field 2 (the command name) may hold spaces and parentheses: fields are counted after the
  // last ')'. starttime is field 22, so the 20th after it.
  const char* p = std::strrchr(buffer, ')');
  if (!p) return -1;
  unsigned long long start_ticks = 0;
  for (int field = 2; field < 22 && p; ++field) p = std::strchr(p + 1, ' ');
  if (!p || std::sscanf(p + 1, "%llu", &start_ticks) != 1) return -1;
  timespec now{};
  if (clock_gettime(CLOCK_BOOTTIME, &now) != 0) return -1;
  const double ticks = double(sysconf(_SC_CLK_TCK));
  if (!(ticks > 0)) return -1;
  return (double(now.tv_sec) + 1e-9 * double(now.tv_nsec) - double(start_ticks) / ticks) * 1e3;
}

Vec3 parse_vec3(const std::string& text, const char* option) {
  Vec3 v;
  size_t start = 0;
  for (int i = 0; i < 3; ++i) {
    const size_t comma = text.find(',', start);
    const bool last = i == 2;
    if (last != (comma == std::string::npos) || !parse_double(text.substr(start, comma - start), v[i]))
      throw Error(std::string(option) + " needs three finite numbers X,Y,Z, got '" + text + "'");
    start = comma + 1;
  }
  return v;
}

void parse_image_size(const std::string& text, unsigned& width, unsigned& height) {
  const size_t x = text.find_first_of("xX");
  const auto bad = [&] {
    return Error("--size needs WxH with 1 <= W, H <= 16384, got '" + text + "'");
  };
  if (x == std::string::npos) throw bad();
  double w, h;
  if (!parse_double(text.substr(0, x), w) || !parse_double(text.substr(x + 1), h)) throw bad();
  if (w != std::floor(w) || h != std::floor(h) || w < 1 || h < 1 || w > 16384 || h > 16384)
    throw bad();
  width = unsigned(w);
  height = unsigned(h);
}

void warn_failed_bricks(uint64_t failed, const std::string& first_error) {
  if (failed)
    std::fprintf(stderr, "warning: %llu bricks could not be read and are not drawn (first: %s)\n",
                 (unsigned long long)failed, first_error.c_str());
}

std::string json_text(const nlohmann::json& j) {
  return j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

void require_utf8(const std::string& text, const std::string& what) {
  // nlohmann's strict dump is the UTF-8 check JSON output would make later (type_error 316).
  try {
    (void)nlohmann::json(text).dump();
  } catch (const nlohmann::json::type_error&) {
    throw Error(what + " is not UTF-8 text");
  }
}

void parse_range(const std::string& text, double& lo, double& hi) {
  const size_t colon = text.find(':');
  if (colon == std::string::npos || !parse_double(text.substr(0, colon), lo) ||
      !parse_double(text.substr(colon + 1), hi) || !(lo < hi))
    throw Error("--range needs LO:HI with finite LO < HI, got '" + text + "'");
  // The table's scale is 1 / (HI - LO): a span that overflows (-1e308:1e308) would map every
  // value to entry 0.
  if (!std::isfinite(hi - lo)) throw Error("--range LO:HI spans more than the largest double, got '" + text + "'");
}

}  // namespace sparsecast::app
