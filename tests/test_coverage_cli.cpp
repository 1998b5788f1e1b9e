// Complete images at any budget (issue 12): on shared volumes, from the smallest budget that
// `render` accepts up to more than the dense size, every pixel that the dense render shows
// non-black is non-black in the sparse one, resident bytes plus maps never exceed the budget,
// and once the budget holds every needed brick the image equals the dense one bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "core/image.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

class Coverage : public ::testing::Test {
 protected:
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }

  // Pixels (of an 8-bit RGBA PNG) that are not black.
  static std::vector<bool> lit(const std::string& png, unsigned& w, unsigned& h) {
    const std::vector<uint8_t> rgba = sparsecast::read_png_rgba8(png, w, h);
    std::vector<bool> out(size_t(w) * h);
    for (size_t i = 0; i < out.size(); ++i) out[i] = rgba[4 * i] || rgba[4 * i + 1] || rgba[4 * i + 2];
    return out;
  }

  void check_volume(const std::string& raw, const std::string& options) {
    ASSERT_TRUE(std::filesystem::exists(raw)) << raw;
    const std::string scv = dir_.file("v.scv"), stats = dir_.file("v.json"), dense = dir_.file("dense.png");
    // A pyramid of maxima: a coarse voxel is at least every fine voxel it covers, so under these
    // rising ramps a coarser level standing in never hides what level 0 shows (with means, a thin
    // feature whose mean falls below the ramp's start would vanish: the kingsnake's thin bones).
    ASSERT_EQ(run("convert " + raw + " -o " + scv + " --force --pyramid max").exit_code, 0);
    // --filter exact: sparse equals dense bit for bit in the exact mode (on lavapipe the linear
    // filter of a sparse image may differ from a dense one's by 2/255 in a few pixels).
    const std::string common = " --size 64x64 --filter exact " + options;
    CommandResult r = run("render " + scv + " -o " + dense + common + " --residency dense");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    unsigned w = 0, h = 0;
    const std::vector<bool> dense_lit = lit(dense, w, h);
    size_t dense_count = 0;
    for (bool b : dense_lit) dense_count += b;
    ASSERT_GT(dense_count, 100u) << "the dense image must show something";

    // The smallest budget: the one the refusal names (budgets below the maps are refused before).
    uint64_t smallest = 0;
    for (uint64_t b = 4096; b < (1ull << 30) && !smallest; b *= 2) {
      r = run("render " + scv + " -o " + dir_.file("x.png") + common + " --budget " + std::to_string(b));
      if (r.exit_code == 0) {
        smallest = b;  // no refusal at all between the maps and this
        break;
      }
      const size_t at = r.err.find("at least ");
      if (at == std::string::npos) continue;  // not even the maps
      const std::string n = r.err.substr(at + 9);
      smallest = std::stoull(n) * (n.find(" KiB") < n.find(" MiB") ? 1024ull : 1024ull * 1024);
    }
    ASSERT_GT(smallest, 0u);

    uint64_t dense_bytes = 0;
    bool saw_stand_in = false, saw_complete = false;
    for (uint64_t budget = smallest;; budget = uint64_t(double(budget) * 1.7)) {
      SCOPED_TRACE("budget " + std::to_string(budget));
      r = run("render " + scv + " -o " + dir_.file("s.png") + common + " --budget " + std::to_string(budget) +
              " --stats " + stats);
      ASSERT_EQ(r.exit_code, 0) << r.err;
      const auto j = nlohmann::json::parse(slurp(stats));
      dense_bytes = j["bytes_dense"].get<uint64_t>();
      EXPECT_LE(j["bytes_resident"].get<uint64_t>() + j["overhead_bytes"].get<uint64_t>(), budget) << j.dump();
      saw_stand_in = saw_stand_in || !j["coarse_level"].is_null();
      unsigned sw = 0, sh = 0;
      const std::vector<bool> sparse_lit = lit(dir_.file("s.png"), sw, sh);
      ASSERT_EQ(sw, w);
      size_t holes = 0;
      for (size_t i = 0; i < dense_lit.size(); ++i) holes += dense_lit[i] && !sparse_lit[i];
      // Every block that is occupied at the fine level is drawn at some level: its fine bricks or
      // its stand-in footprint are resident (blocks_uncovered counts those that are neither; the
      // engine before this one left all but the nearest out when level 1 did not fit).
      EXPECT_EQ(j["blocks_uncovered"], 0) << j["residency_note"];
      std::printf("budget %llu: %zu of %zu lit pixels black (%s)\n", (unsigned long long)budget, holes, dense_count,
                  j["residency_note"].get<std::string>().c_str());
      EXPECT_EQ(holes, 0u) << "pixels that the dense image shows are black: " << j["residency_note"];
      if (j["bricks_missing"] == 0 && j["level"] == 0) {  // (a coarser level drawn whole is not the dense image)
        saw_complete = true;
        EXPECT_EQ(slurp(dir_.file("s.png")), slurp(dense)) << "every needed brick resident: sparse equals dense";
      }
      if (budget > 2 * dense_bytes) break;
    }
    EXPECT_TRUE(saw_stand_in) << "no budget made a coarser level stand in";
    EXPECT_TRUE(saw_complete);
  }

  sparsecast::test_support::TempDir dir_;
};

TEST_F(Coverage, MriHeadIsCompleteUnderEveryBudget) {
  check_volume(std::string(SPARSECAST_SHARED_DATA) + "/niivue_chris_t1_mri/niivue_chris_t1_mri_188x256x190_uint8.raw",
               "--tf ramp:40:150");
}

TEST_F(Coverage, StagBeetleWithShadingIsCompleteUnderEveryBudget) {
  check_volume(std::string(SPARSECAST_SHARED_DATA) + "/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw",
               "--tf ramp:172:3614 --shading on");
}

TEST_F(Coverage, KingsnakeIsCompleteUnderEveryBudget) {
  check_volume(std::string(SPARSECAST_SHARED_DATA) + "/osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw",
               "--tf ramp:106:255");
}

}  // namespace
