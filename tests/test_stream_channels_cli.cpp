// Several channels streamed (issue 28 item 5): a brick file of three channels renders under
// --residency sparse with residency per channel. At a budget that holds level 0 the streamed image
// is the dense one bit for bit; under every skipping mode, in mip and composite, with and without
// --clip, streamed images are identical, also at a budget that only holds a coarser level; a
// hidden channel takes no pages (the stats' per-channel split).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

class StreamChannelsCli : public ::testing::Test {
 protected:
  void SetUp() override {
    // 128 x 64 x 70: 2 x 2 x 3 bricks of 64 x 32 x 32 per channel, the last layer partial (so the
    // stacked channels are padded to whole bricks).
    const CommandResult r = sparsecast::test_support::three_channel_scv(dir_.path(), "128x64x70", "0.1", file_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  // The PNG's bytes; `stats` (optional) gets the --stats JSON.
  std::string render(const std::string& options, nlohmann::json* stats = nullptr) {
    const std::string png = dir_.file("out.png"), json = dir_.file("out.json");
    const CommandResult r =
        run("render " + file_ + " --size 48x40 --eye 300,-120,160 " + options + " -o " + png + " --stats " + json);
    EXPECT_EQ(r.exit_code, 0) << options << ": " << r.err;
    if (stats) *stats = nlohmann::json::parse(slurp(json));
    return slurp(png);
  }

  sparsecast::test_support::TempDir dir_;
  std::string file_ = dir_.file("three.scv");
};

const char* kClip = " --clip 10.5:100.2,4:60.7,-3:50.5";

}  // namespace

TEST_F(StreamChannelsCli, AtFullBudgetTheStreamedImageIsTheDenseOne) {
  // Every skipping mode against the dense --ess none image in mip, and in composite with --clip
  // (the next test has every mode in both blend modes, with and without --clip).
  for (const std::string& look : {std::string(" --blend mip"), " --blend composite" + std::string(kClip)}) {
    const std::string dense = render("--residency dense --ess none" + look);
    for (const std::string ess : {"block", "chebyshev", "anisotropic"}) {
      nlohmann::json j;
      const std::string streamed = render("--residency sparse --ess " + ess + look, &j);
      EXPECT_EQ(j["residency"], "sparse") << ess << look;
      EXPECT_EQ(j["level"], 0) << ess << look;
      EXPECT_EQ(streamed, dense) << "--ess " << ess << look << ": the streamed image differs from the dense one";
    }
  }
}

TEST_F(StreamChannelsCli, UnderASmallBudgetEverySkippingModeGivesTheSameBits) {
  // Level 0 needs 36 pages of 64 KiB (2.3 MiB): 600 KiB holds level 1's 6 (two brick layers per
  // channel, the second padded), which is drawn whole.
  for (const std::string blend : {"mip", "composite"}) {
    for (const std::string& clip : {std::string(), std::string(kClip)}) {
      const std::string look = " --residency sparse --budget 600K --blend " + blend + clip;
      nlohmann::json j;
      const std::string first = render("--ess block" + look, &j);
      EXPECT_EQ(j["level"], 1) << look << ": the budget must leave level 0 out";
      EXPECT_EQ(j["blocks_uncovered"], 0) << look;
      for (const std::string ess : {"chebyshev", "anisotropic"})
        EXPECT_EQ(render("--ess " + ess + look), first) << "--ess " << ess << look;
    }
  }
}

TEST_F(StreamChannelsCli, AHiddenChannelTakesNoPagesAndTheSplitIsReported) {
  nlohmann::json all, two;
  render("--residency sparse --ess chebyshev", &all);
  render("--residency sparse --ess chebyshev --channels 0,2", &two);
  ASSERT_EQ(all["channels"].size(), 3u) << all.dump();
  ASSERT_EQ(two["channels"].size(), 3u) << two.dump();
  uint64_t pages_all = 0, pages_two = 0;
  for (int c = 0; c < 3; ++c) {
    EXPECT_TRUE(all["channels"][c]["drawn"].get<bool>());
    EXPECT_GT(all["channels"][c]["bricks_resident"].get<uint64_t>(), 0u) << c;
    EXPECT_EQ(all["channels"][c]["bricks_resident"], all["channels"][c]["bricks_needed"]) << c;
    pages_all += all["channels"][c]["bricks_resident"].get<uint64_t>();
    pages_two += two["channels"][c]["bricks_resident"].get<uint64_t>();
  }
  EXPECT_FALSE(two["channels"][1]["drawn"].get<bool>());
  EXPECT_EQ(two["channels"][1]["bricks_resident"], 0) << "a hidden channel takes no pages";
  EXPECT_EQ(two["channels"][1]["bytes_resident"], 0);
  EXPECT_EQ(two["channels"][0]["bricks_resident"], all["channels"][0]["bricks_resident"]);
  EXPECT_EQ(two["channels"][2]["bricks_resident"], all["channels"][2]["bricks_resident"]);
  EXPECT_EQ(all["bricks_resident"].get<uint64_t>(), pages_all);
  EXPECT_EQ(two["bricks_resident"].get<uint64_t>(), pages_two);
  EXPECT_EQ(two["bytes_resident"].get<uint64_t>(), pages_two * 64 * 32 * 32);
  // A channel whose window lies above all its values is transparent everywhere: it needs no brick.
  nlohmann::json dark;
  render("--residency sparse --ess chebyshev --blend composite --channel-window 1=256:300", &dark);
  EXPECT_TRUE(dark["channels"][1]["drawn"].get<bool>());
  EXPECT_EQ(dark["channels"][1]["bricks_resident"], 0) << "a transparent channel takes no pages";
  // The hidden set streamed draws what the dense image of the same set draws.
  EXPECT_EQ(render("--residency sparse --ess chebyshev --channels 0,2"),
            render("--residency dense --ess none --channels 0,2"));
}
