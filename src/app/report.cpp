#include "app/report.hpp"

#include <algorithm>
#include <cstdio>

#include "util/atomic_file.hpp"
#include "gpu/context.hpp"

namespace sparsecast::app {

nlohmann::json host_memory_json() {
  // /proc/self/status: VmHWM is peak RSS. On lavapipe the sparse page pool is shared memory,
  // which RSS counts only where a mapping has touched it (our mapping's entries are dropped after
  // each upload; the images' as the shader reads), so the pool's size is reported beside it.
  nlohmann::json j = nlohmann::json::object();
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return j;
  char line[256];
  while (std::fgets(line, sizeof line, f)) {
    char key[64];
    unsigned long long kib = 0;
    if (std::sscanf(line, "%63[^:]: %llu kB", key, &kib) == 2) {
      const std::string k = key;
      if (k == "VmHWM" || k == "VmRSS" || k == "RssAnon" || k == "RssFile" || k == "RssShmem") j[k + "_bytes"] = kib * 1024;
    }
  }
  std::fclose(f);
  // Memory mappings: lavapipe maps every bound sparse page on its own, and the kernel allows
  // vm.max_map_count of them (65530 by default) per process.
  if (const uint64_t n = gpu::process_memory_mappings()) j["memory_mappings"] = n;
  return j;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

void write_text_file(const std::string& path, const std::string& text) {
  AtomicFile out(path);
  out.write(text.data(), text.size());
  out.commit();
}

void print_rank_figures(const ConvertResult& result, double seconds) {
  const ConvertStats& stats = result.stats;
  std::vector<RankFigures> ranks = result.ranks;
  if (ranks.empty())
    ranks.push_back({stats.input_bytes, stats.bricks - stats.empty_bricks, uint64_t(result.info.dims[2]) * result.channels,
                     seconds});
  for (size_t r = 0; r < ranks.size(); ++r) {
    const RankFigures& f = ranks[r];
    std::printf("rank %zu: read %llu bytes (%.1f %% of the input), %llu slices, wrote %llu bricks, %.2f s", r,
                (unsigned long long)f.bytes_read,
                stats.input_bytes ? 100.0 * double(f.bytes_read) / double(stats.input_bytes) : 0.0,
                (unsigned long long)f.slices, (unsigned long long)f.bricks_written, f.seconds);
    if (f.threads)  // a rank of a distributed convert: its threads and phases (parallel_convert.hpp)
      std::printf(" (%u thread%s: slabs %.2f s, of which reading %.2f s; hand-over and top levels %.2f s; "
                  "placing %.2f s; indexes and rename %.2f s)",
                  f.threads, f.threads == 1 ? "" : "s", f.slabs, f.reading, f.meeting, f.placing, f.finishing);
    std::printf("\n");
  }
}

}  // namespace sparsecast::app
