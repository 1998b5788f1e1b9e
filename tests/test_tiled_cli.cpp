// Large stills in tiles (issue 33): `render --tile N` (and any image over 4096x4096 pixels) draws
// tiles of N x N pixels written to the PNG a band at a time: the same bytes as the untiled image.
#include <gtest/gtest.h>

#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

TEST(TiledCli, TilesDrawTheUntiledImageBitForBit) {
  sparsecast::test_support::TempDir dir;
  auto run = [&](const std::string& args) { return run_sparsecast(args, dir.path()); };
  const std::string vol = dir.file("b_40x36x32_uint8.raw");
  ASSERT_EQ(run("synth --shape blobs --dims 40x36x32 --type uint8 --occupancy 0.2 -o " + vol).exit_code, 0);
  // Sizes that are not multiples of the tile or of 8, perspective and orthographic, jittered
  // shading (its hash reads the pixel's own coordinates).
  for (const std::string look : {"--size 200x136 --tf ramp:40:255", "--size 203x77 --view +z --tf ramp:40:255",
                                 "--size 120x120 --tf ramp:40:255 --shading on --jitter on"}) {
    const std::string whole = dir.file("whole.png");
    ASSERT_EQ(run("render " + vol + " " + look + " -o " + whole).exit_code, 0) << look;
    for (const char* tile : {"64", "8", "48"}) {
      const std::string tiled = dir.file(std::string("tiled") + tile + ".png");
      const CommandResult r = run("render " + vol + " " + look + " --tile " + tile + " -o " + tiled);
      ASSERT_EQ(r.exit_code, 0) << look << " --tile " << tile << ": " << r.err;
      EXPECT_TRUE(slurp(tiled) == slurp(whole)) << look << " --tile " << tile;
    }
  }
  for (const char* bad : {"--tile 12", "--tile 20000", "--tile -8"}) {
    const CommandResult r = run("render " + vol + " --size 64x64 " + bad + " -o " + dir.file("x.png"));
    EXPECT_NE(r.exit_code, 0) << bad;
    EXPECT_FALSE(std::filesystem::exists(dir.file("x.png"))) << bad;
  }
}

}  // namespace
