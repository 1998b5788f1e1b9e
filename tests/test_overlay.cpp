// Overlays (core/overlay.hpp, scene/overlays.hpp; issue 33 item 3): the scale bar's length, the
// triad's colours where its axes point, the colour bar's ends, tiles drawing the whole image's
// pixels, the unit read from a source's metadata, and the scene's "overlays" parsed once.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "core/overlay.hpp"
#include "scene/overlays.hpp"
#include "scene/scene_desc.hpp"
#include "util/error.hpp"

namespace {

using namespace sparsecast;

// A camera looking along +z with image-up -y (render --view +z): x to the right, y down.
OverlayInputs ortho_inputs(unsigned w, unsigned h, double ortho_height) {
  OverlayInputs in;
  in.camera.eye = {10, 10, -10};
  in.camera.at = {10, 10, 5};
  in.camera.up = {0, -1, 0};
  in.camera.ortho = true;
  in.camera.ortho_height = ortho_height;
  in.width = w, in.height = h;
  return in;
}

bool is(const float* p, float r, float g, float b) { return p[0] == r && p[1] == g && p[2] == b && p[3] == 1.0f; }

TEST(Overlay, RoundLengthsAreOneTwoFiveStepsAtMostTheValue) {
  EXPECT_DOUBLE_EQ(round_length_125(0.37), 0.2);
  EXPECT_DOUBLE_EQ(round_length_125(1.0), 1.0);
  EXPECT_DOUBLE_EQ(round_length_125(7.3), 5.0);
  EXPECT_DOUBLE_EQ(round_length_125(19.99), 10.0);
  EXPECT_DOUBLE_EQ(round_length_125(1000.0), 1000.0);
  EXPECT_DOUBLE_EQ(round_length_125(0.0021), 0.002);
}

TEST(Overlay, ScaleBarIsItsLengthOverThePixelSize) {
  for (const double height : {100.0, 37.5, 0.013}) {
    OverlayInputs in = ortho_inputs(200, 100, height);
    in.show.scale_bar = true;
    in.unit = LengthUnit::Micrometre;
    const auto bar = scale_bar_layout(in);
    ASSERT_TRUE(bar);
    const double p = height / 100;  // world units per pixel
    EXPECT_LE(bar->length, p * 200 / 5 * (1 + 1e-12));
    EXPECT_GT(bar->length, p * 200 / 5 / 2.5);  // 1-2-5 steps are at most 2.5 apart
    EXPECT_NEAR(bar->pixels, bar->length / p, 0.5 + 1e-9);
    EXPECT_NE(bar->label.find("\xC2\xB5m"), std::string::npos) << bar->label;
    // Drawn: exactly `pixels` white pixels on the bar's first row, from x0.
    ImageRGBA img(200, 100);
    draw_overlays(img, 0, 0, in);
    int white = 0, first = -1;
    for (unsigned x = 0; x < 200; ++x)
      if (is(img.at(x, bar->y0), 1, 1, 1)) {
        ++white;
        if (first < 0) first = int(x);
      }
    EXPECT_EQ(white, bar->pixels) << height;
    EXPECT_EQ(first, bar->x0);
  }
  OverlayInputs in = ortho_inputs(200, 100, 100);
  EXPECT_EQ(scale_bar_layout(in)->label, "20 units");  // no unit known
  // Perspective: the pixel size at the target, 2 d tan(fov / 2) / height.
  in.camera.ortho = false;
  in.camera.fov_deg = 90;
  EXPECT_NEAR(world_per_pixel(in.camera, 100), 2 * 15.0 / 100, 1e-12);
}

TEST(Overlay, AxesAreRedGreenBlueWhereTheyPoint) {
  OverlayInputs in = ortho_inputs(128, 128, 10);
  in.show.axes = true;
  ImageRGBA img(128, 128);
  draw_overlays(img, 0, 0, in);
  // Seen along +z with up -y: x points right, y down, z into the screen (a dot at the centre).
  unsigned red_right = 0, green_below = 0, red_elsewhere = 0, green_elsewhere = 0;
  // The triad's centre: where blue sits (z seen end on: its label over the centre).
  double sx = 0, sy = 0, n = 0;
  for (unsigned y = 0; y < 128; ++y)
    for (unsigned x = 0; x < 128; ++x)
      if (is(img.at(x, y), 0, 0, 1)) sx += x, sy += y, ++n;
  ASSERT_GT(n, 0) << "no blue pixel";
  const int cx = int(std::lround(sx / n)), cy = int(std::lround(sy / n));
  EXPECT_LT(cx, 64);  // bottom-left
  EXPECT_GT(cy, 64);
  for (unsigned y = 0; y < 128; ++y)
    for (unsigned x = 0; x < 128; ++x) {
      const float* p = img.at(x, y);
      const bool right = int(x) > cx + 3 && std::abs(int(y) - cy) <= 3, below = int(y) > cy + 3 && std::abs(int(x) - cx) <= 3;
      if (is(p, 1, 0, 0)) (right ? red_right : red_elsewhere)++;
      if (is(p, 0, 1, 0)) (below ? green_below : green_elsewhere)++;
    }
  EXPECT_GE(red_right, 8u);
  EXPECT_GE(green_below, 8u);
  EXPECT_LE(red_elsewhere, 40u);    // the x label's pixels
  EXPECT_LE(green_elsewhere, 40u);  // the y label's
}

TEST(Overlay, ColorBarEndsAreTheTableAtLoAndHi) {
  OverlayInputs in = ortho_inputs(96, 64, 10);
  in.show.colorbar = true;
  TransferFunction tf;
  tf.points = {{10, {0, 0, 1, 0.0}}, {50, {1, 0.5, 0, 0.25}}, {90, {1, 1, 1, 0.5}}};
  in.bars.push_back({tf, 10, 90});
  ImageRGBA img(96, 64);
  draw_overlays(img, 0, 0, in);
  // The bar's column: the rightmost opaque column of its top row below the margin.
  const unsigned top = 4, bh = 32;
  int col = -1;
  for (unsigned x = 0; x < 96; ++x)
    if (img.at(x, top)[3] == 1.0f) col = int(x);
  ASSERT_GE(col, 0);
  const auto hi = color_bar_rgb(in.bars[0], 90), lo = color_bar_rgb(in.bars[0], 10);
  EXPECT_EQ(hi[0], 1.0);  // the table's colour at its largest opacity
  EXPECT_EQ(hi[2], 1.0);
  EXPECT_EQ(lo[2], 0.0);  // opacity 0: black
  const float* t = img.at(unsigned(col), top);
  const float* b = img.at(unsigned(col), top + bh - 1);
  EXPECT_TRUE(is(t, float(hi[0]), float(hi[1]), float(hi[2])));
  EXPECT_TRUE(is(b, float(lo[0]), float(lo[1]), float(lo[2])));
  // Half way up: the table at 50, at half the largest opacity.
  const auto mid = color_bar_rgb(in.bars[0], 50);
  EXPECT_DOUBLE_EQ(mid[0], 0.5);
  EXPECT_DOUBLE_EQ(mid[1], 0.25);
}

TEST(Overlay, TilesDrawTheWholeImagesPixels) {
  OverlayInputs in = ortho_inputs(203, 77, 10);
  in.show = {true, true, true};
  in.unit = LengthUnit::Millimetre;
  TransferFunction tf;
  tf.points = {{0, {1, 0.5, 0, 0}}, {1, {1, 0.5, 0, 1}}};
  in.bars = {{tf, 0, 1}, {tf, -3.5, 1e6}};
  ImageRGBA whole(203, 77);
  draw_overlays(whole, 0, 0, in);
  for (unsigned tile : {8u, 24u, 64u}) {
    for (unsigned y = 0; y < 77; y += tile)
      for (unsigned x = 0; x < 203; x += tile) {
        ImageRGBA part(std::min(tile, 203 - x), std::min(tile, 77 - y));
        draw_overlays(part, x, y, in);
        for (unsigned r = 0; r < part.height; ++r)
          for (unsigned c = 0; c < part.width; ++c)
            for (int k = 0; k < 4; ++k)
              ASSERT_EQ(part.at(c, r)[k], whole.at(x + c, y + r)[k]) << tile << " at " << x + c << "," << y + r;
      }
  }
  // Nothing asked: nothing drawn.
  ImageRGBA none(203, 77);
  in.show = {};
  draw_overlays(none, 0, 0, in);
  for (float v : none.pixels) ASSERT_EQ(v, 0.0f);
}

TEST(Overlay, UnitsComeFromTheSourceOrTheScene) {
  EXPECT_EQ(spacing_unit_of({{"units", {{"x", "micrometer"}, {"y", "micrometer"}, {"z", "micrometer"}}}}),
            LengthUnit::Micrometre);
  EXPECT_EQ(spacing_unit_of({{"units", {{"x", "nanometer"}, {"y", "nanometer"}, {"z", "micrometer"}}}}),
            LengthUnit::Unknown);  // mixed
  EXPECT_EQ(spacing_unit_of({{"spatial_units", "mm"}}), LengthUnit::Millimetre);
  EXPECT_EQ(spacing_unit_of({{"spatial_units", ""}}), LengthUnit::Unknown);
  EXPECT_EQ(spacing_unit_of_scv(R"({"source_metadata": {"spatial_units": "um"}})"), LengthUnit::Micrometre);
  EXPECT_EQ(spacing_unit_of_scv("not json"), LengthUnit::Unknown);
  EXPECT_EQ(parse_length_unit("\xC2\xB5m", "u"), LengthUnit::Micrometre);
  EXPECT_THROW(parse_length_unit("furlong", "u"), Error);
  // The scene file's "overlays": parsed into typed values and written back the same.
  const nlohmann::json doc = {{"overlays", {{"scale_bar", true}, {"axes", false}, {"unit", "mm"}}}};
  const SceneDesc d = scene_desc_from_json(doc, ".", "scene");
  EXPECT_EQ(d.overlays.scale_bar, true);
  EXPECT_EQ(d.overlays.axes, false);
  EXPECT_FALSE(d.overlays.colorbar);
  EXPECT_EQ(d.overlays.unit, LengthUnit::Millimetre);
  EXPECT_EQ(scene_desc_from_json(to_json(d), ".", "again").overlays, d.overlays);
  EXPECT_EQ(overlay_set(d.overlays), (OverlaySet{true, false, false}));
  EXPECT_THROW(scene_desc_from_json({{"overlays", {{"scalebar", true}}}}, ".", "scene"), Error);
  EXPECT_THROW(scene_desc_from_json({{"overlays", {{"axes", 1}}}}, ".", "scene"), Error);
  EXPECT_EQ(parse_overlays("scale-bar,colorbar"), (OverlaySet{true, false, true}));
  EXPECT_EQ(parse_overlays("none"), OverlaySet{});
  EXPECT_THROW(parse_overlays("axes,,"), Error);
}

}  // namespace
