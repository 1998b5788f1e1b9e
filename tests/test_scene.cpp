// The typed scene (issue 26): one precedence rule, one JSON form that reads back into the same
// description, range checks that hold for both sources, and the one function that resolves the
// device's choices.
#include <gtest/gtest.h>

#include <fstream>

#include "core/default_tf.hpp"
#include "util/error.hpp"
#include "scene/choices.hpp"
#include "scene/scene.hpp"
#include "scene/scene_desc.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using sparsecast::test_support::TempDir;

namespace {

SceneDesc from_text(const std::string& text) {
  return scene_desc_from_json(nlohmann::json::parse(text), "/data", "scene test.json");
}

}  // namespace

TEST(SceneDesc, TheCommandLineWinsTheSceneFillsInTheDefaultsComeLast) {
  SceneDesc cli, file, defaults;
  cli.quality.sampling = 2.0;
  file.quality.sampling = 0.5;
  file.quality.ert_threshold = 0.9;
  defaults.quality.ert_threshold = 0.5;
  defaults.width = 1024, defaults.height = 768;
  file.width = 300, file.height = 200;
  const SceneDesc m = merge(cli, merge(file, defaults));
  EXPECT_EQ(m.quality.sampling, 2.0);
  EXPECT_EQ(m.quality.ert_threshold, 0.9);
  EXPECT_EQ(m.width, 300u);
  EXPECT_EQ(m.height, 200u);
  EXPECT_FALSE(m.quality.ert.has_value());  // nobody gave it: left to load_scene's default
}

TEST(SceneDesc, ACameraReplacesACameraWholeAndAProjectionAloneRefinesIt) {
  SceneDesc cli, file;
  file.camera.eye = Vec3{1, 2, 3};
  file.camera.ortho = true;
  file.camera.ortho_height = 50.0;
  cli.camera.view = "+z";
  SceneDesc m = merge(cli, file);
  EXPECT_EQ(m.camera.view, "+z");
  EXPECT_FALSE(m.camera.eye.has_value());
  EXPECT_FALSE(m.camera.ortho.has_value());  // an orthographic scene renders in perspective with --view
  SceneDesc fov_only;
  fov_only.camera.fov = 45.0;
  m = merge(fov_only, file);
  EXPECT_EQ(m.camera.fov, 45.0);
  EXPECT_TRUE(m.camera.eye.has_value());
  EXPECT_EQ(m.camera.ortho_height, 50.0);
}

TEST(SceneDesc, TheScenesVolumeSectionIsForItsOwnVolumeOnly) {
  SceneDesc cli, file;
  file.volume.path = "/data/a_8x8x8_uint8.raw";
  file.volume.range = std::pair{1.0, 9.0};
  file.volume.dims = Dims{8, 8, 8};
  SceneDesc m = merge(cli, file);
  EXPECT_EQ(m.volume.path, "/data/a_8x8x8_uint8.raw");
  EXPECT_EQ(m.volume.range, (std::pair{1.0, 9.0}));
  cli.volume.path = "other.scv";
  m = merge(cli, file);
  EXPECT_EQ(m.volume.path, "other.scv");
  EXPECT_FALSE(m.volume.range.has_value());
  EXPECT_FALSE(m.volume.dims.has_value());
}

TEST(SceneDesc, EffectOptionsOverrideTheScenesEffectsField) {
  SceneDesc cli, file;
  Effects e;
  e.shading = true;
  e.ambient = 0.6;
  e.jitter = true;
  e.jitter_seed = 5;
  file.effects = e;
  cli.effect_overrides.jitter = JitterChoice{false, false, 1};
  const Effects m = effective_effects(merge(cli, file));
  EXPECT_TRUE(m.shading);
  EXPECT_EQ(m.ambient, 0.6);
  EXPECT_FALSE(m.jitter);
}

TEST(SceneDesc, TheJsonFormReadsBackIntoTheSameDescription) {
  const SceneDesc d = from_text(R"({
    "description": "test",
    "volume": {"path": "v_4x4x4_uint8.raw", "dims": [4, 4, 4], "type": "uint8", "spacing": [1, 2, 0.5],
               "range": [0.25, 200.125]},
    "transfer_function": {"points": [[0, 0, 0, 0, 0], [100, 1, 0.5, 0.25, 0.75]]},
    "camera": {"eye": [0.1, 0.2, 0.30000000000000004], "at": [1, 2, 3], "up": [0, 0, 1], "fov": 33.3,
               "ortho": true, "ortho_height": 12.5},
    "image": {"width": 333, "height": 222},
    "quality": {"sampling": 1.37, "ess": "anisotropic", "filter": "auto", "cells": "off", "block": 8,
                "ert": false, "ert_threshold": 0.95},
    "residency": {"mode": "sparse", "budget": "64M", "max_image_bytes": 1048576},
    "device": "lavapipe",
    "effects": {"shading": {"ambient": 0.4}, "jitter": {"seed": 9}}
  })");
  EXPECT_EQ(d.volume.path, "/data/v_4x4x4_uint8.raw");  // relative to the scene's folder
  EXPECT_EQ(d.residency.budget_bytes, 64ull << 20);
  EXPECT_TRUE(d.quality.filter->is_auto());
  EXPECT_EQ(d.quality.ess->fixed, EssMode::Anisotropic);
  const nlohmann::json once = to_json(d);
  const SceneDesc back = scene_desc_from_json(once, "/elsewhere", "scene back.json");
  EXPECT_EQ(to_json(back), once);
  EXPECT_EQ(back.camera.eye->z, 0.30000000000000004);  // full precision
  EXPECT_EQ(back.quality.block, 8u);
  EXPECT_EQ(back.device, gpu::DevicePreference::Lavapipe);
  EXPECT_EQ(effective_effects(back).jitter_seed, 9u);
}

TEST(SceneDesc, NumbersThatMakeNoSenseAreRefusedFromEitherSource) {
  for (const char* text : {R"({"camera": {"ortho": true, "ortho_height": 0}})",
                           R"({"camera": {"ortho_height": 1e308}})", R"({"quality": {"sampling": 1e-300}})",
                           R"({"quality": {"sampling": 0}})", R"({"camera": {"fov": 0}})",
                           R"({"camera": {"fov": 180}})", R"({"quality": {"ert_threshold": 1.5}})",
                           R"({"residency": {"budget": ""}})", R"({"residency": {"budget": 0}})",
                           R"({"quality": {"ess": "fast"}})", R"({"quality": {"cells": "maybe"}})",
                           R"({"volume": {"spacing": [1, 0, 1]}})", R"({"camera": {"view": "+w"}})"})
    EXPECT_THROW(from_text(text), Error) << text;
  SceneDesc cli;
  cli.quality.sampling = 1e-300;
  EXPECT_THROW(validate(cli), Error);
  cli.quality.sampling = 1.0 / 1024;
  EXPECT_NO_THROW(validate(cli));
  cli.camera.ortho_height = 1e308;
  EXPECT_THROW(validate(cli), Error);
  EXPECT_THROW(parse_byte_size("", "--budget"), Error);
}

TEST(SceneChoices, AutoIsResolvedPerDeviceWithoutTouchingTheScene) {
  TempDir dir;
  const std::string raw = dir.file("v_16x16x16_uint8.raw");
  {
    std::ofstream out(raw, std::ios::binary);
    for (int i = 0; i < 16 * 16 * 16; ++i) out.put(char(i % 200));
  }
  SceneDesc d;
  d.volume.path = raw;
  const Scene scene = load_scene(d, {});
  const RenderChoices cpu = resolve_choices(scene, {true, true, true});
  EXPECT_EQ(cpu.settings.ess, EssMode::Anisotropic);  // a volume in memory on a CPU device
  EXPECT_EQ(cpu.settings.filter, Filter::Linear);
  EXPECT_EQ(cpu.block, 1u);
  EXPECT_TRUE(cpu.allow_cell_skipping);
  const RenderChoices gpu = resolve_choices(scene, {false, true, false});
  EXPECT_EQ(gpu.settings.ess, EssMode::Chebyshev);
  EXPECT_EQ(gpu.settings.filter, Filter::Exact);
  EXPECT_EQ(gpu.block, 4u);
  EXPECT_FALSE(gpu.allow_cell_skipping);
  EXPECT_TRUE(scene.ess.is_auto());  // nothing written back
  EXPECT_TRUE(scene.filter.is_auto());
  EXPECT_FALSE(cpu.neighbour_texels);  // the device could not hold them (the fourth trait)
  // A CPU device that can hold the neighbour texels keeps them where the exact filter draws one
  // channel in memory: asked for, or where the device does not filter linearly. The auto filter
  // stays linear (a brick file of the volume, streamed, has no neighbour texels: one picture).
  const RenderChoices linear = resolve_choices(scene, {true, true, true, true});
  EXPECT_EQ(linear.settings.filter, Filter::Linear);
  EXPECT_FALSE(linear.neighbour_texels);
  EXPECT_TRUE(resolve_choices(scene, {true, true, false, true}).neighbour_texels);
  SceneDesc exact = d;
  exact.quality.filter = AutoOr<Filter>{Filter::Exact};
  EXPECT_TRUE(resolve_choices(load_scene(exact, {}), {true, true, true, true}).neighbour_texels);
  EXPECT_FALSE(resolve_choices(load_scene(exact, {}), {false, true, true, true}).neighbour_texels);  // not on a GPU
  SceneDesc on = d;
  on.quality.cells = CellSkipping::On;
  on.quality.ess = AutoOr<EssMode>{EssMode::None};
  EXPECT_THROW(resolve_choices(load_scene(on, {}), {true, true, true}), Error);
}

// Clipping (issue 28 item 6): the scene's clip object reads into typed values, writes back the
// same, merges field by field with --clip (the box), and refuses what makes no sense in one line.
TEST(SceneDesc, TheClipReadsBackMergesAndRefusesNonsense) {
  const SceneDesc d = from_text(R"({"clip": {"box": [[1.5, 10], [-2, 3.25], [0, 0.30000000000000004]],
    "planes": [{"point": [1, 2, 3], "normal": [0, 0, -1]}, {"point": [0, 0, 0], "normal": [1e-30, 1, 0]}]}})");
  ASSERT_TRUE(d.clip.box.has_value());
  EXPECT_EQ((*d.clip.box)[1][1], 3.25);
  ASSERT_TRUE(d.clip.planes.has_value());
  ASSERT_EQ(d.clip.planes->size(), 2u);
  EXPECT_EQ((*d.clip.planes)[0].normal.z, -1.0);
  const nlohmann::json once = to_json(d);
  const SceneDesc back = scene_desc_from_json(once, "/elsewhere", "scene back.json");
  EXPECT_EQ(back.clip, d.clip);
  EXPECT_EQ((*back.clip.box)[2][1], 0.30000000000000004);  // full precision
  EXPECT_EQ(to_json(back), once);
  // The command line's box replaces the scene's box; the scene's planes stay.
  SceneDesc cli;
  cli.clip.box = parse_clip_box("0:1,0:2,0:3");
  const SceneDesc m = merge(cli, d);
  EXPECT_EQ((*m.clip.box)[2][1], 3.0);
  EXPECT_EQ(m.clip.planes, d.clip.planes);
  EXPECT_EQ(clip_of(m.clip).planes.size(), 2u);
  EXPECT_FALSE(merge(SceneDesc{}, SceneDesc{}).clip.box.has_value());
  const std::string seven = R"({"point": [0, 0, 0], "normal": [1, 0, 0]})";
  std::string planes = seven;
  for (int i = 0; i < 6; ++i) planes += ", " + seven;
  const std::pair<std::string, std::string> bad[] = {
      {R"({"clip": {"box": [[1, 1], [0, 1], [0, 1]]}})", "empty along x"},
      {R"({"clip": {"box": [[0, 1], [0, 1], [5, -5]]}})", "empty along z"},
      {R"({"clip": {"box": [[0, 1], [0, 1]]}})", "clip.box must be"},
      {R"({"clip": {"planes": [{"point": [0, 0, 0], "normal": [0, 0, 0]}]}})", "normal must not be zero"},
      {R"({"clip": {"planes": [{"point": [0, 0, 0]}]}})", "needs a point and a normal"},
      {R"({"clip": {"planes": [)" + planes + "]}}", "at most 6"},
      {R"({"clip": {"sphere": 1}})", "unknown key"}};
  for (const auto& [text, want] : bad) {
    try {
      from_text(text);
      ADD_FAILURE() << text << " was accepted";
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(want), std::string::npos) << text << ": " << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
  }
  for (const char* text : {"0:1,0:1", "0:1,1:0,0:1", "0:1,0:1,0:nan", "a:b,0:1,0:1", "0:1,0:1,0:1,0:1", "0:inf,0:1,0:1"})
    EXPECT_THROW(parse_clip_box(text, "--clip"), Error) << text;
}

// Issue 28 item 8: the table drawn when none is given comes from the histogram (core/default_tf.hpp).
TEST(DefaultTransferFunction, ARampFromTheBackgroundsEdgeToTheForegroundsTopQuantile) {
  ValueHistogram h;
  h.lo = 0, h.hi = 1024;
  h.counts.assign(kDefaultTfBins, 0);
  h.counts[0] = 9000;                                 // background
  for (size_t b = 500; b < 700; ++b) h.counts[b] = 5;  // the object: values 500..700, uniform
  const double w = (h.hi - h.lo) / kDefaultTfBins;
  const TransferFunction tf = default_transfer_function(h);
  ASSERT_EQ(tf.points.size(), 2u);
  const double t0 = tf.points[0].value, t1 = tf.points[1].value;
  EXPECT_GE(t0, h.lo + w);   // the background bin lies below it: transparent
  EXPECT_LE(t0, 500 * w);    // at or below the object's first value
  // The top quantile of the counts above t0: kDefaultTfTopQuantile of 200 bins past bin 500.
  EXPECT_NEAR(t1, (500 + kDefaultTfTopQuantile * 200) * w, w);
  EXPECT_EQ(tf.points[0].rgba[3], 0.0);
  EXPECT_EQ(tf.points[1].rgba[3], kDefaultTfAlpha);
  EXPECT_EQ(tf.points[0].rgba[0], kDefaultTfGreyLow);
  EXPECT_EQ(tf.points[1].rgba[0], 1.0);
  // The background is transparent, the object shows, its top is not opaque (interiors show).
  EXPECT_EQ(tf.evaluate(0)[3], 0.0);
  EXPECT_GT(tf.evaluate(600)[3], 0.0);
  EXPECT_LT(tf.evaluate(1024)[3], 0.5);
  // Deterministic: the same counts, the same points.
  const TransferFunction again = default_transfer_function(h);
  EXPECT_EQ(again.points[0].value, t0);
  EXPECT_EQ(again.points[1].value, t1);
}

TEST(DefaultTransferFunction, NothingToSeparateFallsBackToThePlainRamp) {
  ValueHistogram h;
  h.lo = 10, h.hi = 50;
  h.counts.assign(kDefaultTfBins, 0);
  const auto plain = [&](const TransferFunction& tf) {
    ASSERT_EQ(tf.points.size(), 2u);
    EXPECT_EQ(tf.points[0].value, h.lo + 0.25 * (h.hi - h.lo));
    EXPECT_EQ(tf.points[1].value, h.hi);
    EXPECT_EQ(tf.points[1].rgba[3], 1.0);
  };
  plain(default_transfer_function(h));  // empty
  h.counts[7] = 100;                    // one value
  plain(default_transfer_function(h));
  h.lo = h.hi = 5;                      // a constant volume
  const TransferFunction c = default_transfer_function(h);
  ASSERT_EQ(c.points.size(), 2u);
  EXPECT_LT(c.points[0].value, c.points[1].value);
}

TEST(DefaultTransferFunction, LoadSceneUsesTheRuleWithoutATableAndTheTableWhenGiven) {
  TempDir dir;
  const std::string raw = dir.file("v_32x32x32_uint8.raw");
  DenseVolume v;
  v.info.dims = {32, 32, 32};
  v.data.assign(32 * 32 * 32, 0);
  for (size_t i = 0; i < v.data.size(); ++i)  // a bright cube in a dark background
    if ((i % 32) >= 8 && (i % 32) < 24 && (i / 32 % 32) >= 8 && (i / 32 % 32) < 24 && i / 1024 >= 8 && i / 1024 < 24)
      v.data[i] = uint8_t(100 + i % 100);
  sparsecast::test_support::write_bytes(raw, v.data);
  SceneDesc d;
  d.volume.path = raw;
  const Scene scene = load_scene(d, {});
  ASSERT_TRUE(scene.histogram.has_value());
  EXPECT_EQ(scene.histogram->total(), v.info.voxel_count());  // a small volume: every voxel counted
  const TransferFunction rule = default_transfer_function(value_histogram(v, scene.lo, scene.hi));
  ASSERT_EQ(scene.tf.points.size(), rule.points.size());
  for (size_t i = 0; i < rule.points.size(); ++i) EXPECT_EQ(scene.tf.points[i].value, rule.points[i].value);
  EXPECT_GT(scene.tf.points[0].value, 0.0);     // the background (0) is transparent
  EXPECT_LE(scene.tf.points[0].value, 100.0);   // the cube is not
  d.tf = TransferFunction::ramp(3, 7);
  const Scene given = load_scene(d, {});
  EXPECT_FALSE(given.histogram.has_value());
  EXPECT_EQ(given.tf.points[0].value, 3.0);
}
