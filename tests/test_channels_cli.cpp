// Several channels through the command line (issue 28): a brick file of three channels (three
// inputs to one convert) renders as a MIP of every channel in the palette's colours by default,
// --channels, --channel-color and --channel-window change the picture, the scene in --stats
// draws the same bytes, and what cannot be drawn is a one-line error.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "core/image.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

class ChannelsCli : public ::testing::Test {
 protected:
  void SetUp() override {
    const CommandResult r = sparsecast::test_support::three_channel_scv(dir_.path(), "40x36x32", "0.15", file_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  std::string render(const std::string& options, const std::string& name) {
    const std::string png = dir_.file(name + ".png");
    const CommandResult r = run("render " + file_ + " --size 48x40 " + options + " -o " + png);
    EXPECT_EQ(r.exit_code, 0) << options << ": " << r.err;
    return slurp(png);
  }

  sparsecast::test_support::TempDir dir_;
  std::string file_ = dir_.file("three.scv");
};

}  // namespace

TEST_F(ChannelsCli, EveryChannelIsDrawnAsAMipInThePalettesColours) {
  const std::string stats = dir_.file("all.json");
  const std::string all = render("--stats " + stats, "all");
  const auto j = nlohmann::json::parse(slurp(stats));
  EXPECT_EQ(j["blend"], "mip") << "several channels: MIP by default";
  // Channel 0 alone is cyan (0, 1, 1) by the palette for three channels: no red anywhere.
  render("--channels 0", "zero");
  unsigned w = 0, h = 0;
  const auto px = sparsecast::read_png_rgba8(dir_.file("zero.png"), w, h);
  size_t lit = 0;
  for (size_t i = 0; i < size_t(w) * h; ++i) {
    EXPECT_EQ(px[4 * i], 0) << "pixel " << i;
    EXPECT_EQ(px[4 * i + 1], px[4 * i + 2]) << "pixel " << i;
    lit += px[4 * i + 1] > 40;
  }
  EXPECT_GT(lit, 50u);
  const std::string pair = render("--channels 0,2", "pair");
  EXPECT_NE(all, slurp(dir_.file("zero.png")));
  EXPECT_NE(all, pair);
  EXPECT_NE(all, render("--channel-color 1=#ff0000", "red"));
  EXPECT_NE(all, render("--channel-window 2=100:255", "window"));
  EXPECT_NE(all, render("--blend composite", "composite"));
  // The scene in the stats draws the same bytes (channels, looks and mode carried).
  const std::string again_stats = dir_.file("red.json");
  render("--channel-color 1=#ff0000 --channels 1,2 --stats " + again_stats, "red2");
  const std::string scene = dir_.file("red.scene.json");
  std::ofstream(scene) << nlohmann::json::parse(slurp(again_stats))["scene"].dump();
  ASSERT_EQ(run("render --scene " + scene + " -o " + dir_.file("again.png")).exit_code, 0);
  EXPECT_EQ(slurp(dir_.file("again.png")), slurp(dir_.file("red2.png")));
}

TEST_F(ChannelsCli, WhatCannotBeDrawnIsAOneLineError) {
  const std::pair<std::string, std::string> cases[] = {
      {"--channels 3", "channel 3 is out of range: the volume has 3 channels (0..2)"},
      {"--channel-gamma 7=2", "channel 7 is out of range"},
      {"--channels 0,0", "listed twice"},
      {"--channels 1,x", "not a channel index"},
      {"--channel-color 1=2,0,0", "colour"},
      {"--filter linear", "one channel"},
      {"--shading on", "one channel"},
  };
  for (const auto& [options, message] : cases) {
    const CommandResult r = run("render " + file_ + " --size 16x16 " + options + " -o " + dir_.file("x.png"));
    EXPECT_NE(r.exit_code, 0) << options;
    EXPECT_NE(r.err.find(message), std::string::npos) << options << ": " << r.err;
    // One line of error (a device line may come before it, as for every device-side check).
    size_t errors = 0;
    for (size_t at = r.err.find("error"); at != std::string::npos; at = r.err.find("error", at + 1)) ++errors;
    EXPECT_EQ(errors, 1u) << options << ": " << r.err;
    EXPECT_EQ(r.err.back(), '\n');
  }
}
