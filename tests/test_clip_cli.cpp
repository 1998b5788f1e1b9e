// Clipping through the command line and the scene file (issue 28 item 6): --clip and the
// scene's clip planes change the picture, are carried by the scene the stats hold (render
// --scene of it draws the same bytes), draw the same bytes under every --ess mode and --blend
// mode, dense and streamed from a brick file under a small budget; bad clips are one-line
// errors with a non-zero exit.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

class ClipCli : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(run("synth --shape blobs --dims 128x96x80 --type uint8 -o " + raw_).exit_code, 0);
    ASSERT_EQ(run("convert " + raw_ + " -o " + scv_).exit_code, 0);
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  sparsecast::test_support::TempDir dir_;
  const std::string raw_ = dir_.file("b_128x96x80_uint8.raw"), scv_ = dir_.file("b.scv");
};

// A box off the sample grid; the same three faces' planes below cut through the blobs.
const std::string kCommon = " --tf ramp:120:255 --size 64x56 --filter exact --eye 300,-150,260";
const std::string kBox = " --clip 10.3:90.7,-1:70.2,5.1:100";
const std::string kPlanes =
    R"("planes": [{"point": [50.3, 0, 0], "normal": [1, 0.2, 0]}, {"point": [0, 0, 41.7], "normal": [0.1, 0, -1]}])";

TEST_F(ClipCli, TheClipIsDrawnCarriedByTheSceneAndExactUnderEveryMode) {
  const std::string scene = dir_.file("planes.json");
  std::ofstream(scene) << R"({"volume": {"path": ")" + raw_ + R"("}, "clip": {)" + kPlanes + "}}";
  for (const std::string blend : {"composite", "mip", "average", "additive"}) {
    const std::string b = " --blend " + blend;
    ASSERT_EQ(run("render " + raw_ + kCommon + b + " --ess none -o " + dir_.file("whole.png")).exit_code, 0);
    // The box alone and the planes alone once; both (the scene's planes, the command line's box) in every mode.
    std::vector<std::string> clips = {kBox + " --scene " + scene};
    if (blend == "composite") clips.insert(clips.end(), {kBox, " --scene " + scene});
    for (const std::string& clip : clips) {
      const std::string want = dir_.file("want.png"), stats = dir_.file("want.json");
      const CommandResult r = run("render " + raw_ + kCommon + b + clip + " --ess none -o " + want + " --stats " + stats);
      ASSERT_EQ(r.exit_code, 0) << r.err;
      EXPECT_NE(slurp(want), slurp(dir_.file("whole.png"))) << blend << clip << ": the clip changed nothing";
      const auto j = nlohmann::json::parse(slurp(stats));
      EXPECT_EQ(j["scene"]["clip"].contains("box"), clip.find("--clip") != std::string::npos) << j["scene"].dump();
      EXPECT_EQ(j["scene"]["clip"].contains("planes"), clip.find("--scene") != std::string::npos) << j["scene"].dump();
      // The saved scene draws the same bytes.
      const std::string saved = dir_.file("saved.json");
      std::ofstream(saved) << j["scene"].dump();
      ASSERT_EQ(run("render --scene " + saved + " -o " + dir_.file("again.png")).exit_code, 0);
      EXPECT_EQ(slurp(dir_.file("again.png")), slurp(want)) << blend << clip << ": the saved scene";
      // Every skipping mode once (composite, box and planes); one elsewhere: ClipTest.* and
      // Sparse.AClippedBrickFileDrawsTheDenseVolumesBits take every mode in-process.
      const bool every = blend == "composite" && &clip == &clips.front();
      for (const std::string& ess : every ? std::vector<std::string>{"block", "chebyshev", "anisotropic"}
                                         : std::vector<std::string>{"chebyshev"}) {
        const std::string got = dir_.file("got.png");
        ASSERT_EQ(run("render " + raw_ + kCommon + b + clip + " --ess " + ess + " --cells on -o " + got).exit_code, 0);
        EXPECT_EQ(slurp(got), slurp(want)) << blend << clip << " --ess " << ess;
        // Streamed from the brick file with half its bricks resident (every needed one).
        const std::string streamed = dir_.file("streamed.png"), sj = dir_.file("streamed.json");
        const CommandResult s = run("render " + scv_ + kCommon + b + clip + " --budget 2M --ess " + ess + " -o " +
                                    streamed + " --stats " + sj);
        ASSERT_EQ(s.exit_code, 0) << s.err;
        const auto js = nlohmann::json::parse(slurp(sj));
        ASSERT_EQ(js["residency"], "sparse");
        ASSERT_EQ(js["bricks_missing"], 0);
        ASSERT_EQ(js["blocks_drawn_coarser"], 0);
        EXPECT_EQ(slurp(streamed), slurp(want)) << blend << clip << " streamed, --ess " << ess;
      }
    }
  }
}

TEST_F(ClipCli, BadClipsAreOneLineErrors) {
  const std::pair<std::string, std::string> bad[] = {
      {"--clip 5:1,0:1,0:1", "empty along x"},  {"--clip 0:1,0:1", "X0:X1,Y0:Y1,Z0:Z1"},
      {"--clip 0:1,0:1,0:nan", "X0:X1,Y0:Y1,Z0:Z1"}, {"--clip 0:1,2:2,0:1", "empty along y"}};
  for (const auto& [args, want] : bad) {
    const CommandResult r = run("render " + raw_ + " " + args + " -o " + dir_.file("x.png"));
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.err.find(want), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir_.file("x.png"))) << args;
  }
  const std::string scene = dir_.file("s.json");
  std::ofstream(scene) << R"({"volume": {"path": ")" + raw_ +
                              R"("}, "clip": {"planes": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]}})";
  const CommandResult r = run("render --scene " + scene + " -o " + dir_.file("x.png"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("normal must not be zero"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

}  // namespace
