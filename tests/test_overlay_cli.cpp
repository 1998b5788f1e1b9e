// Overlays in `render` and `movie` (issue 33 item 3): the scale bar's length in pixels for a known
// orthographic view, the triad's and colour bar's pixels, the volume's pixels elsewhere unchanged,
// tiled == untiled with every overlay on, and movie frames equal to `render --scene` of their scene.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli_runner.hpp"
#include "core/image.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

struct Png {
  unsigned w = 0, h = 0;
  std::vector<uint8_t> px;
  const uint8_t* at(unsigned x, unsigned y) const { return &px[(size_t(y) * w + x) * 4]; }
};
Png load(const std::string& path) {
  Png p;
  p.px = sparsecast::read_png_rgba8(path, p.w, p.h);
  return p;
}
bool rgb(const uint8_t* p, int r, int g, int b) { return p[0] == r && p[1] == g && p[2] == b; }

class OverlayCli : public ::testing::Test {
 protected:
  void SetUp() override {
    vol_ = dir_.file("b_40x36x32_uint8.raw");
    ASSERT_EQ(run("synth --shape blobs --dims 40x36x32 --type uint8 --occupancy 0.2 -o " + vol_).exit_code, 0);
    // A blue-ish table: the volume never draws pure white, red or green, which only overlays do.
    std::ofstream(dir_.file("tf.json")) << R"({"points": [[40, 0.2, 0.4, 1, 0], [255, 0.2, 0.4, 1, 0.6]]})";
    look_ = vol_ + " --spacing 0.5,0.5,2 --tf " + dir_.file("tf.json");
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  sparsecast::test_support::TempDir dir_;
  std::string vol_, look_;
};

TEST_F(OverlayCli, ScaleBarIsThePhysicalLengthOverThePixelSize) {
  const std::string png = dir_.file("bar.png");
  const CommandResult r = run("render " + look_ + " --view +z --size 128x96 --overlay scale-bar --scale-unit um -o " + png);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // --view +z of a 20 x 18 world-unit slice at 128x96: the orthographic height is max(18, 20 / (4/3))
  // = 18, so a pixel is 18 / 96 world units; the bar is the 1-2-5 length at most a fifth of the width.
  const double p = 18.0 / 96, target = p * 128 / 5;
  double length = 1;
  for (double base = 1e-3; base <= 1e3; base *= 10)
    for (double f : {1.0, 2.0, 5.0})
      if (f * base <= target) length = f * base;
  const Png img = load(png);
  // The longest run of white pixels in the lower right quarter is the bar.
  unsigned longest = 0;
  for (unsigned y = img.h / 2; y < img.h; ++y) {
    unsigned run_len = 0;
    for (unsigned x = img.w / 2; x < img.w; ++x) {
      run_len = rgb(img.at(x, y), 255, 255, 255) ? run_len + 1 : 0;
      longest = std::max(longest, run_len);
    }
  }
  EXPECT_NEAR(double(longest), length / p, 1.0) << "bar " << length << " world units";
  // Bad overlay options: one line, no output.
  for (const std::string bad : {"--overlay scalebar", "--overlay axes,", "--scale-unit furlong"}) {
    const std::string out = dir_.file("bad.png");
    const CommandResult b = run("render " + look_ + " --size 64x64 " + bad + " -o " + out);
    EXPECT_NE(b.exit_code, 0) << bad;
    EXPECT_FALSE(std::filesystem::exists(out)) << bad;
    EXPECT_EQ(std::count(b.err.begin(), b.err.end(), '\n'), 1) << b.err;
  }
}

TEST_F(OverlayCli, OverlaysLeaveTheVolumeElsewhereAndTilesDrawTheSamePixels) {
  const std::string plain = dir_.file("plain.png"), with = dir_.file("with.png");
  const std::string args = "render " + look_ + " --size 128x96";
  ASSERT_EQ(run(args + " -o " + plain).exit_code, 0);
  const CommandResult r = run(args + " --overlay scale-bar,axes,colorbar -o " + with);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_EQ(run(args + " --overlay none -o " + dir_.file("none.png")).exit_code, 0);
  EXPECT_TRUE(slurp(dir_.file("none.png")) == slurp(plain));  // off: today's image
  const Png a = load(plain), b = load(with);
  // The overlays sit in three corners: the colour bar top right (half the height and its lo label),
  // the triad bottom left, the scale bar bottom right. Everything else is the volume as it was.
  unsigned changed = 0, red = 0, green = 0, white = 0;
  for (unsigned y = 0; y < a.h; ++y)
    for (unsigned x = 0; x < a.w; ++x) {
      const bool differs = !std::equal(a.at(x, y), a.at(x, y) + 3, b.at(x, y));
      const bool bar = x >= a.w / 2 && y < a.h / 2 + 6, triad = x < 48 && y >= a.h - 48, scale = x >= a.w / 2 && y >= a.h - 20;
      if (differs) {
        ++changed;
        EXPECT_TRUE(bar || triad || scale) << "pixel " << x << "," << y << " changed";
      }
      red += triad && rgb(b.at(x, y), 255, 0, 0);
      green += triad && rgb(b.at(x, y), 0, 255, 0);
      white += scale && rgb(b.at(x, y), 255, 255, 255);
    }
  EXPECT_GT(changed, 100u);
  EXPECT_GT(red, 5u);
  EXPECT_GT(green, 5u);
  EXPECT_GT(white, 10u);
  // Tiled (render --tile): each tile drawn with its offset, the untiled bytes.
  for (const std::string look : {"--size 128x96", "--size 203x77 --view -x"}) {
    const std::string whole = dir_.file("whole.png");
    const std::string base = "render " + look_ + " " + look + " --overlay scale-bar,axes,colorbar";
    ASSERT_EQ(run(base + " -o " + whole).exit_code, 0);
    for (const char* tile : {"8", "48"}) {
      const std::string tiled = dir_.file("tiled.png");
      ASSERT_EQ(run(base + " --tile " + tile + " -o " + tiled).exit_code, 0);
      EXPECT_TRUE(slurp(tiled) == slurp(whole)) << look << " --tile " << tile;
    }
  }
}

TEST_F(OverlayCli, MovieFramesAreRenderOfTheirSceneWithOverlays) {
  const std::string args = look_ + " --size 96x64 --overlay axes,scale-bar,colorbar --turntable 90 --frames 3";
  const CommandResult m = run("movie " + args + " -o " + dir_.file("f%03d.png"));
  ASSERT_EQ(m.exit_code, 0) << m.err;
  for (int k : {0, 2}) {
    const std::string scene = dir_.file("scene.json"), png = dir_.file("render.png");
    ASSERT_EQ(run("movie " + args + " --scene-of-frame " + std::to_string(k) + " -o " + scene).exit_code, 0);
    const nlohmann::json s = nlohmann::json::parse(slurp(scene));
    EXPECT_EQ(s["overlays"]["axes"], true);
    const CommandResult r = run("render --scene " + scene + " -o " + png);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    char name[16];
    std::snprintf(name, sizeof name, "f%03d.png", k);
    EXPECT_TRUE(slurp(dir_.file(name)) == slurp(png)) << "frame " << k;
  }
  // The turn moves the triad: frames 0 and 2 differ in its corner.
  EXPECT_FALSE(slurp(dir_.file("f000.png")) == slurp(dir_.file("f002.png")));
}

}  // namespace
