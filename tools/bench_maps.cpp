// Benchmark helper: the skip maps' rebuild after a transfer-function change, on the block grid of
// a brick file's level 0 (its summaries merged at block size B), with the host builder (the
// default on CPU devices) and, for a round, the device passes; the two tables alternate, so each
// build follows a change. Not part of the product.
//   sparsecast_bench_maps FILE.scv B LO1:HI1 LO2:HI2 [ROUNDS] [--device-rounds N]
#include <vulkan/vulkan.h>

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "gpu/context.hpp"
#include "gpu/vk_check.hpp"
#include "io/scv_reader.hpp"
#include "render/skip_maps.hpp"
#include "shared_types.h"

using namespace sparsecast;

namespace {
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}
TransferFunction ramp(const std::string& text) {
  const auto colon = text.find(':');
  if (colon == std::string::npos) throw Error("a ramp is LO:HI, not '" + text + "'");
  return TransferFunction::ramp(std::stod(text.substr(0, colon)), std::stod(text.substr(colon + 1)));
}
}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 5) throw Error("usage: sparsecast_bench_maps FILE.scv B LO1:HI1 LO2:HI2 [ROUNDS] [DEVICE_ROUNDS]");
    const ScvReader reader(argv[1]);
    const unsigned block = unsigned(std::stoul(argv[2]));
    const int rounds = argc > 5 ? std::stoi(argv[5]) : 7;
    const int device_rounds = argc > 6 ? std::stoi(argv[6]) : 1;
    const auto& h = reader.header();
    const ValueMapping mapping = make_value_mapping(h.type, h.value_min, h.value_max, shader::kLutSize);
    const BlockGrid grid = make_block_grid(h.dims, block);
    const std::vector<uint32_t> ranges = reader.read_block_ranges(0, mapping, block);
    const std::vector<uint32_t> prefixes[2] = {
        opacity_prefix(build_lut(ramp(argv[3]), mapping, shader::kLutSize)),
        opacity_prefix(build_lut(ramp(argv[4]), mapping, shader::kLutSize))};
    gpu::Context context;
    VkSamplerCreateInfo info{VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO};
    info.magFilter = info.minFilter = VK_FILTER_NEAREST;
    info.addressModeU = info.addressModeV = info.addressModeW = VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE;
    VkSampler sampler = VK_NULL_HANDLE;
    gpu::check_vk(vkCreateSampler(context.device(), &info, nullptr, &sampler), "vkCreateSampler");
    std::printf("device: %s; grid %ux%ux%u (%zu blocks, B = %u)\n", context.device_name().c_str(), grid.map[0],
                grid.map[1], grid.map[2], grid.block_count(), block);
    for (const MapBuilder builder : {MapBuilder::Host, MapBuilder::Device}) {
      const int n = builder == MapBuilder::Host ? rounds : device_rounds;
      if (n == 0) continue;
      SkipMaps maps(context, sampler, builder);
      maps.reset(grid, ranges);
      std::vector<double> occupancy, distance, total;
      for (int r = 0; r < n + 1; ++r) {  // build 0 is the first after upload; not in the medians
        const MapBuildTimes t = maps.build(prefixes[r % 2]);
        if (r == 0) {
          std::printf("%s first build: occupancy %.1f ms, distance %.1f ms\n",
                      builder == MapBuilder::Host ? "host" : "device", t.occupancy_ms, t.distance_ms);
          continue;
        }
        occupancy.push_back(t.occupancy_ms);
        distance.push_back(t.distance_ms);
        total.push_back(t.occupancy_ms + t.distance_ms);
      }
      std::printf("%s rebuild after a table change, median of %d: occupancy %.1f ms, distance %.1f ms, both %.1f ms\n",
                  builder == MapBuilder::Host ? "host" : "device", n, median(occupancy), median(distance),
                  median(total));
      if (builder == MapBuilder::Host) {  // the octant maps of --ess anisotropic, after each change
        // One octant (what a view whose rays share one needs) and all 8.
        for (const uint8_t mask : {uint8_t(1), uint8_t(0xFF)}) {
          maps.build(prefixes[1]);
          const double first = maps.build_octants(mask, 2);
          std::vector<double> octants;
          for (int r = 0; r < n; ++r) {
            maps.build(prefixes[r % 2]);
            octants.push_back(maps.build_octants(mask, 2));
          }
          std::printf("host octant maps (%s): first %.1f ms, rebuild after a table change, median of %d: %.1f ms\n",
                      mask == 1 ? "one octant" : "all 8", first, n, median(octants));
        }
      }
    }
    vkDestroySampler(context.device(), sampler, nullptr);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sparsecast_bench_maps: error: %s\n", e.what());
    return 1;
  }
}
