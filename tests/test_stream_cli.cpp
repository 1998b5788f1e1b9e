// The streaming engine driven as a viewer drives it (issue 12), through `sparsecast stream`: a
// camera path with transfer-function changes under a budget. Each re-plan must bind and unbind
// exactly the difference, no brick may be read from the file inside the frame loop, resident
// bytes stay within the budget, every block occupied at the fine level is drawn at some level,
// the validation layer stays quiet, and at the end every resident page holds its brick's bytes.
// (The 200-view, 2,000-frame run is a benchmark: docs/benchmarks.md.)
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "scv_patch.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

class StreamCli : public ::testing::Test {
 protected:
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path(), "SPARSECAST_VALIDATION=1"); }
  sparsecast::test_support::TempDir dir_;
};

TEST_F(StreamCli, ACameraPathWithTableChangesBindsExactlyTheDifferenceAndReadsNothingInTheFrameLoop) {
  const std::string raw =
      std::string(SPARSECAST_SHARED_DATA) + "/osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw";
  ASSERT_TRUE(std::filesystem::exists(raw)) << raw;
  const std::string scv = dir_.file("k.scv"), json = dir_.file("s.json");
  ASSERT_EQ(run("convert " + raw + " -o " + scv).exit_code, 0);
  const CommandResult r = run("stream " + scv + " --tf ramp:106:255 --budget 4M --size 64x64 --views 40 --tf-changes 10 "
                              "--frames 120 --json " + json);
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const auto j = nlohmann::json::parse(slurp(json));
  EXPECT_EQ(j["views"], 40);
  EXPECT_EQ(j["tf_changes"], 10);
  EXPECT_EQ(j["frames"], 120);
  EXPECT_GT(j["replans_checked"].get<uint64_t>(), 30u);
  EXPECT_EQ(j["replans_exact_difference"], j["replans_checked"]) << j["first_mismatch"];
  EXPECT_GT(j["bricks_unbound"].get<uint64_t>(), 0u) << "the budget must make the path evict bricks";
  EXPECT_EQ(j["bricks_read_in_frame_loop"], 0);
  EXPECT_EQ(j["frames_over_budget"], 0);
  EXPECT_EQ(j["frames_with_uncovered_blocks"], 0);
  EXPECT_GT(j["pages_checked"].get<uint64_t>(), 10u);
  EXPECT_EQ(j["pages_wrong"], 0);
  if (j["validation_enabled"].get<bool>()) {
    EXPECT_EQ(j["validation_errors"], 0);
  } else {
    std::printf("note: the Vulkan validation layer is not installed; validation not checked\n");
  }
  // A short run: RSS is printed and loosely bounded here; the 2,000-frame soak (benchmarks.md)
  // holds it within +-5 %.
  EXPECT_LT(j["rss_after_warmup_high"].get<double>(), 0.10);
  EXPECT_GT(j["rss_after_warmup_low"].get<double>(), -0.10);
}

TEST_F(StreamCli, BadPathOptionsAreOneLineErrors) {
  const std::string raw = std::string(SPARSECAST_SHARED_DATA) + "/osv_fuel/osv_fuel_64x64x64_uint8_from_zfp.raw";
  const std::string scv = dir_.file("f.scv");
  ASSERT_EQ(run("convert " + raw + " -o " + scv).exit_code, 0);
  for (const std::string bad : {" --views 10 --frames 5", " --views 0", " --views 4 --tf-changes 5 --frames 8",
                                " --slice-ms 0", " --residency dense"}) {
    const CommandResult r = run("stream " + scv + bad);
    EXPECT_EQ(r.exit_code, 1) << bad << ": " << r.err;
    EXPECT_NE(r.err.find("error"), std::string::npos) << bad << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << bad << ": " << r.err;
  }
  const CommandResult r = run("stream " + raw + " --dims 64x64x64 --type uint8");
  EXPECT_EQ(r.exit_code, 1) << r.err;
}

// Issue 27: one needed brick's payload flipped (its CRC fails). stream said nothing and counted
// nothing; now it follows render's rule: one warning with the count and the first error,
// bricks_failed in the JSON, exit 0 (the frames are drawn without that brick).
TEST_F(StreamCli, ACorruptBrickIsWarnedAndCountedAsRenderDoes) {
  ASSERT_EQ(run("synth --shape shells --dims 200x100x70 -o " + dir_.file("s_200x100x70_uint8.raw")).exit_code, 0);
  ASSERT_EQ(run("convert " + dir_.file("s_200x100x70_uint8.raw") + " -o " + dir_.file("s.scv")).exit_code, 0);
  auto bad = sparsecast::test_support::ScvPatch::load(dir_.file("s.scv"));
  ASSERT_TRUE(bad.corrupt_brick_payload(0, 60));
  bad.save(dir_.file("bad.scv"));
  const std::string common = " --size 48x40 --tf ramp:60:255";
  CommandResult r = run("stream " + dir_.file("bad.scv") + common + " --views 4 --tf-changes 0 --frames 8 --json " +
                        dir_.file("s.json"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: 1 bricks could not be read or bound and are not drawn (first: "), std::string::npos) << r.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(dir_.file("s.json")))["bricks_failed"], 1);
  r = run("render " + dir_.file("bad.scv") + common + " -o " + dir_.file("b.png") + " --stats " + dir_.file("r.json"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: 1 bricks could not be read or bound and are not drawn (first: "), std::string::npos) << r.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(dir_.file("r.json")))["bricks_failed"], 1);
}

}  // namespace

// Lavapipe's mapping limit (issue 31): a limit that the merged mappings of the whole resident set
// fit leaves every needed brick resident and prints no sysctl note, where two mappings per page
// (the rule before) would have left about half of them out. SPARSECAST_MAX_MAP_COUNT stands for
// vm.max_map_count: the limit is set 250 above what the process ends with, plus the guard's
// margin (gpu::Context::kMappingMargin); on lavapipe the process makes about 90 mappings after
// the first budget is taken, and a few dozen more for a while during the stream, while the
// 288 pages (256 fine, 32 stand-in) would take 576 by the old rule.
TEST_F(StreamCli, TheMappingLimitLeavesEveryBrickThatFitsResident) {
  const std::string raw = dir_.file("m_256x256x256_uint8.raw"), scv = dir_.file("m.scv");
  ASSERT_EQ(run("synth --shape noise --dims 256x256x256 --type uint8 -o " + raw).exit_code, 0);
  ASSERT_EQ(run("convert " + raw + " -o " + scv).exit_code, 0);
  const std::string args = "render " + scv + " -o " + dir_.file("m.png") + " --size 64x64 --tf ramp:60:255 --filter exact --stats ";
  CommandResult r = run(args + dir_.file("m0.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j0 = nlohmann::json::parse(slurp(dir_.file("m0.json")));
  if (!j0["host_memory"].contains("memory_mappings") || j0["device"].get<std::string>().find("llvmpipe") == std::string::npos)
    GTEST_SKIP() << "lavapipe's mappings are what this counts";
  const uint64_t mappings = j0["host_memory"]["memory_mappings"], needed = j0["bricks_occupied"];
  ASSERT_EQ(j0["bricks_resident"], needed);
  ASSERT_GE(needed, 200u);
  const uint64_t limit = mappings + 4096 + 250;
  r = run_sparsecast(args + dir_.file("m1.json"), dir_.path(), "SPARSECAST_MAX_MAP_COUNT=" + std::to_string(limit));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("vm.max_map_count"), std::string::npos) << r.err;
  const auto j1 = nlohmann::json::parse(slurp(dir_.file("m1.json")));
  EXPECT_EQ(j1["bricks_resident"], needed) << r.err;
  EXPECT_EQ(j1["bricks_failed"], 0);
  EXPECT_LE(j1["host_memory"]["memory_mappings"].get<uint64_t>(), limit);
  EXPECT_EQ(slurp(dir_.file("m.png")).size() > 0, true);
}
