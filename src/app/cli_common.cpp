#include "app/cli_common.hpp"

#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <vector>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>

#include "util/error.hpp"
#include "io/chunk_store.hpp"

namespace sparsecast::app {

double peak_rss_mib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;  // ru_maxrss is in KiB on Linux
}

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

namespace {
std::vector<void (*)(CLI::App&)>& registered_commands() {
  static std::vector<void (*)(CLI::App&)> commands;  // built before main, read in main
  return commands;
}
}  // namespace

CommandRegistration::CommandRegistration(void (*add)(CLI::App&)) { registered_commands().push_back(add); }

void add_commands(CLI::App& app) {
  // Every command that opens an input may open a Zarr URL: the option is the program's, given
  // before or after the command (fallthrough, which the commands added below inherit).
  app.fallthrough();
  app.add_option_function<double>(
         "--http-timeout",
         [](double s) {
           zarr::HttpOptions o = zarr::http_options();
           o.timeout_s = s;
           zarr::set_http_options(o);
         },
         "Seconds an HTTP(S) request of a Zarr URL may take in all, before it is tried again (default 30)")
      ->check(CLI::Range(0.001, 86400.0))
      ->trigger_on_parse();
  app.add_option_function<int>(
         "--http-connections",
         [](int n) {
           zarr::HttpOptions o = zarr::http_options();
           o.max_concurrent = o.max_concurrent_kept_alive = n;
           zarr::set_http_options(o);
         },
         "HTTP(S) requests of a Zarr URL in flight at once (default 6, growing to 32 while the server keeps connections alive)")
      ->check(CLI::Range(1, 256))
      ->trigger_on_parse();
  add_render_command(app);
  add_synth_command(app);
  add_bench_command(app);
  add_stream_command(app);
  add_convert_commands(app);
  add_sweep_command(app);
  add_movie_command(app);
  add_index_command(app);
  for (auto add : registered_commands()) add(app);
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

}  // namespace sparsecast::app
