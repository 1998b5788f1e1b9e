// --blend through the command line and the scene file (issue 28): the mode is drawn, named in
// --stats, carried by the scene the stats hold (render --scene of it draws the same bytes), and a
// bad value is one line with a non-zero exit.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

TEST(BlendCli, EachModeIsDrawnNamedAndCarriedByTheScene) {
  sparsecast::test_support::TempDir dir;
  auto run = [&](const std::string& args) { return run_sparsecast(args, dir.path()); };
  const std::string vol = dir.file("b_48x40x36_uint8.raw");
  ASSERT_EQ(run("synth --shape blobs --dims 48x40x36 --type uint8 -o " + vol).exit_code, 0);
  std::string composite;
  for (const std::string mode : {"composite", "mip", "average", "additive", "minip", "iso:140.5"}) {
    const std::string png = dir.file(mode + ".png"), stats = dir.file(mode + ".json");
    const CommandResult r = run("render " + vol + " --size 48x40 --tf ramp:60:255 --blend " + mode + " -o " + png +
                                " --stats " + stats);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto j = nlohmann::json::parse(slurp(stats));
    EXPECT_EQ(j["blend"], mode);
    if (mode == "composite") {
      composite = slurp(png);
      EXPECT_FALSE(j["scene"].contains("blend") && j["scene"]["blend"] != "composite");
      continue;
    }
    EXPECT_NE(slurp(png), composite) << mode << " drew the composite picture";
    EXPECT_EQ(j["scene"]["blend"], mode);
    // The scene the stats hold draws the same bytes.
    const std::string scene = dir.file(mode + ".scene.json");
    std::ofstream(scene) << j["scene"].dump();
    ASSERT_EQ(run("render --scene " + scene + " -o " + dir.file(mode + ".again.png")).exit_code, 0);
    EXPECT_EQ(slurp(dir.file(mode + ".again.png")), slurp(png)) << mode;
  }
  // The command line overrides the scene's mode.
  ASSERT_EQ(run("render --scene " + dir.file("mip.scene.json") + " --blend composite -o " + dir.file("c.png")).exit_code, 0);
  EXPECT_EQ(slurp(dir.file("c.png")), composite);
}

TEST(BlendCli, BadModesAreOneLineErrors) {
  sparsecast::test_support::TempDir dir;
  auto run = [&](const std::string& args) { return run_sparsecast(args, dir.path()); };
  const std::string vol = dir.file("b_16x16x16_uint8.raw");
  ASSERT_EQ(run("synth --shape blobs --dims 16x16x16 --type uint8 -o " + vol).exit_code, 0);
  for (const std::string bad : {"--blend max", "--blend iso", "--blend iso:", "--blend iso:1e999", "--blend iso:nan", "--blend iso:12abc",
                                "--blend mip --shading on", "--blend iso:100 --gradient-opacity 0:1,100:1"}) {
    const CommandResult r = run("render " + vol + " " + bad + " -o " + dir.file("x.png"));
    EXPECT_NE(r.exit_code, 0) << bad;
    EXPECT_NE(r.err.find("blend"), std::string::npos) << bad << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << bad << ": " << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir.file("x.png"))) << bad;
  }
  const std::string scene = dir.file("s.json");
  std::ofstream(scene) << "{\"volume\": {\"path\": \"" + vol + "\"}, \"blend\": \"sum\"}";
  const CommandResult r = run("render --scene " + scene + " -o " + dir.file("x.png"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("blend must be"), std::string::npos) << r.err;
}

}  // namespace
