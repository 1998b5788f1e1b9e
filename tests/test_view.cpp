// The viewer's parts that need no window: camera control, the transfer-function model, replay
// files, and the saved scene (scene_json read back by load_scene).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "app/report.hpp"
#include "scene/scene.hpp"
#include "scene/scene_desc.hpp"
#include "util/error.hpp"
#include "shared_types.h"
#include "view/orbit.hpp"
#include "view/keyframes.hpp"
#include "view/replay.hpp"
#include "view/tf_model.hpp"

namespace fs = std::filesystem;
using namespace sparsecast;
using namespace sparsecast::view;

namespace {
Camera test_camera() {
  Camera c;
  c.eye = {50, -120, 30};
  c.at = {32, 24, 16};
  c.up = {0, 0, 1};
  return c;
}
fs::path temp_dir(const char* name) {
  const fs::path d = fs::path(::testing::TempDir()) / (std::string(name) + "_" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}
}  // namespace

TEST(Orbit, RotationKeepsTheDistanceAndTheUpVectorPerpendicular) {
  Orbit o(test_camera(), {64, 48, 32});
  const double d0 = length(o.camera().eye - o.camera().at);
  for (int i = 0; i < 200; ++i) o.rotate(37.0, -23.0, 480.0);  // many turns, over the poles
  const Camera& c = o.camera();
  EXPECT_NEAR(length(c.eye - c.at), d0, 1e-9 * d0);
  EXPECT_NEAR(dot(normalize(c.up), normalize(c.at - c.eye)), 0.0, 1e-9);
  EXPECT_NO_THROW(make_view_rays(c, {1, 1, 1}, 640, 480));
  // Half the viewport height is 90 degrees: four of them, horizontally, bring the eye back.
  Orbit q(test_camera(), {64, 48, 32});
  for (int i = 0; i < 4; ++i) q.rotate(240.0, 0.0, 480.0);
  EXPECT_NEAR(length(q.camera().eye - test_camera().eye), 0.0, 1e-9 * d0);
  q.rotate(240.0, 0.0, 480.0);
  EXPECT_GT(length(q.camera().eye - test_camera().eye), 0.5 * d0);
}

TEST(Orbit, PanMovesEyeAndTargetTogetherAndZoomStaysInBounds) {
  Orbit o(test_camera(), {64, 48, 32});
  o.pan(100, 0, 480);
  const Camera& c = o.camera();
  EXPECT_NEAR(length((c.eye - c.at) - (test_camera().eye - test_camera().at)), 0.0, 1e-9);
  EXPECT_GT(length(c.at - test_camera().at), 1.0);
  o.reset();
  EXPECT_EQ(o.camera().eye.x, test_camera().eye.x);
  for (int i = 0; i < 1000; ++i) o.zoom(1);  // never reaches the target
  EXPECT_GT(length(o.camera().eye - o.camera().at), 0.0);
  EXPECT_NO_THROW(make_view_rays(o.camera(), {1, 1, 1}, 640, 480));
  for (int i = 0; i < 2000; ++i) o.zoom(-1);
  EXPECT_LE(length(o.camera().eye - o.camera().at), 1001 * length(Vec3{64, 48, 32}));
  o.axis("+z", 640, 480);
  EXPECT_TRUE(o.camera().ortho);
}

TEST(TfModel, PointsStayOrderedAndTheMergedFunctionFollowsTheCurveAndTheMap) {
  TransferFunction start = TransferFunction::ramp(50, 200);
  TfModel m(start, 0, 255);
  ASSERT_EQ(m.points().size(), 2u);
  const size_t i = m.add(120, 0.5);
  EXPECT_EQ(i, 1u);
  m.move(1, 500, 2.0);  // clamped between its neighbours and to [0, 1]
  EXPECT_EQ(m.points()[1].value, 200);
  EXPECT_EQ(m.points()[1].alpha, 1.0);
  EXPECT_TRUE(m.remove(1));
  EXPECT_FALSE(m.remove(0));  // two points stay
  m.set_colormap("viridis");
  const TransferFunction tf = m.build();
  EXPECT_GE(tf.points.size(), 33u);
  for (size_t k = 1; k < tf.points.size(); ++k) EXPECT_LE(tf.points[k - 1].value, tf.points[k].value);
  // The merged function's opacity is the curve's, its colour the map's, everywhere.
  for (double v : {0.0, 50.0, 80.0, 125.0, 199.0, 255.0}) {
    const auto rgba = tf.evaluate(v);
    EXPECT_NEAR(rgba[3], m.alpha_at(v), 1e-12) << v;
    EXPECT_NEAR(rgba[3], start.evaluate(v)[3], 1e-12) << v;
  }
  EXPECT_NEAR(tf.evaluate(0)[0], colormap("viridis", 0)[0], 1e-12);
  EXPECT_NEAR(tf.evaluate(255)[1], colormap("viridis", 1)[1], 1e-12);
  EXPECT_THROW(m.set_colormap("jet"), Error);
  // Deterministic: the same model gives the same points, bit for bit.
  const TransferFunction again = m.build();
  ASSERT_EQ(again.points.size(), tf.points.size());
  for (size_t k = 0; k < tf.points.size(); ++k) EXPECT_EQ(again.points[k].rgba, tf.points[k].rgba);
  // A step (two points at one value) stays a step.
  m.set_points({{0, 0}, {100, 0}, {100, 1}, {255, 1}});
  const TransferFunction step = m.build();
  EXPECT_EQ(step.evaluate(99.999)[3], 0.0);
  EXPECT_EQ(step.evaluate(100)[3], 1.0);
}

TEST(Replay, FilesAreCheckedAndRandomIsReproducible) {
  const fs::path d = temp_dir("replay");
  auto write = [&](const std::string& text) {
    std::ofstream(d / "r.json") << text;
    return (d / "r.json").string();
  };
  const auto events = read_replay(write(R"({"events": [
      {"type": "drag", "from": [1, 2], "to": [3, 4], "duration": 1, "button": "middle"},
      {"after": 0.5, "type": "tf", "points": [[0, 0], [10, 1]], "colormap": "bone"},
      {"type": "wait_refined"}, {"random": {"seconds": 30, "seed": 7}}]})"));
  ASSERT_GT(events.size(), 10u);
  EXPECT_EQ(events[0].button, 2);
  EXPECT_EQ(events[1].after, 0.5);
  EXPECT_EQ(events[1].points.size(), 2u);
  const auto again = read_replay(write(R"([{"random": {"seconds": 30, "seed": 7}}])"));
  ASSERT_EQ(again.size(), events.size() - 3);
  for (size_t i = 0; i < again.size(); ++i) EXPECT_EQ(again[i].from, events[i + 3].from);
  for (const char* bad : {R"([{"type": "drag", "from": [1, 2]}])", R"([{"type": "fly"}])",
                          R"([{"type": "wheel", "steps": "two"}])", R"([{"type": "key", "key": "x", "shift": true}])",
                          R"({"events": 3})", R"([{"type": "resize", "size": [0, 10]}])",
                          R"([{"type": "channel", "visible": true}])", R"([{"type": "channel", "channel": 1, "visible": 1}])",
                          R"([{"type": "channel", "channel": 64}])", R"([{"type": "blend", "mode": "brightest"}])", R"([{"type": "blend", "mode": "iso:x"}])",
                          R"([{"type": "clip", "box": [[0, 1], [0, 1]]}])", R"([{"type": "clip", "box": [[2, 1], [0, 1], [0, 1]]}])"})
    EXPECT_THROW(read_replay(write(bad)), Error) << bad;
  // The panel's channel list, blend mode and clip box (issue 28).
  const auto panel = read_replay(write(R"([
      {"type": "channel", "channel": 2, "visible": false, "color": [1, 0.5, 0], "window": [10, 90], "gamma": 2},
      {"type": "blend", "mode": "iso:12.5"}, {"type": "clip", "box": [[0, 8], [1, 9], [2, 10]]}, {"type": "clip", "box": null},
      {"type": "tf", "channel": 1, "points": [[0, 0], [10, 1]]}])"));
  ASSERT_EQ(panel.size(), 5u);
  EXPECT_EQ(panel[0].kind, ReplayEvent::Kind::Channel);
  EXPECT_EQ(panel[0].channel, 2);
  EXPECT_EQ(panel[0].visible, false);
  EXPECT_EQ(panel[0].color->y, 0.5);
  EXPECT_EQ((*panel[0].window)[1], 90);
  EXPECT_EQ(panel[0].gamma, 2.0);
  EXPECT_EQ(panel[1].blend.mode, BlendMode::Iso);
  EXPECT_EQ(panel[1].blend.iso_value, 12.5);
  EXPECT_EQ((*panel[2].box)[1][1], 9);
  EXPECT_FALSE(panel[3].box.has_value());
  EXPECT_EQ(panel[4].channel, 1);
}

TEST(Replay, DragsArePlayedOverTheirDurationAndWaitsTimeOut) {
  struct Recorder : Replay::Handler {
    std::vector<std::array<double, 3>> drags;
    int wheels = 0;
    bool is_refined = false;
    void drag(int, double x, double y, int phase) override { drags.push_back({x, y, double(phase)}); }
    void wheel(double) override { ++wheels; }
    void key(const std::string&) override {}
    void tf(const ReplayEvent&) override {}
    void channel(const ReplayEvent&) override {}
    void blend(BlendChoice) override {}
    void clip(const std::optional<ClipBox>&) override {}
    void camera(const Camera&) override {}
    bool refined() const override { return is_refined; }
    void mark(const std::string&) override {}
    void screenshot(const std::string&) override {}
    void save_scene(const std::string&) override {}
    void window(const ReplayEvent&) override {}
  } h;
  ReplayEvent drag;
  drag.kind = ReplayEvent::Kind::Drag;
  drag.from = {0, 0};
  drag.to = {100, 0};
  drag.duration = 1.0;
  ReplayEvent wait;
  wait.kind = ReplayEvent::Kind::WaitRefined;
  wait.duration = 5;
  ReplayEvent wheel;
  wheel.kind = ReplayEvent::Kind::Wheel;
  Replay r({drag, wait, wheel});
  for (double t : {0.0, 0.25, 0.5, 1.0}) r.step(t, h);
  ASSERT_EQ(h.drags.size(), 5u);  // press, then moves at 0, 25, 50 and the release at 100
  EXPECT_EQ(h.drags[0][2], 0);
  EXPECT_EQ(h.drags[3][0], 50);
  EXPECT_EQ(h.drags[4][0], 100);
  EXPECT_EQ(h.drags[4][2], 2);
  r.step(2.0, h);
  EXPECT_EQ(h.wheels, 0);  // still waiting for the refined frame
  h.is_refined = true;
  r.step(3.0, h);
  r.step(3.0, h);
  EXPECT_EQ(h.wheels, 1);
  EXPECT_TRUE(r.done());
  Replay never({wait});
  h.is_refined = false;
  never.step(0.0, h);
  EXPECT_THROW(never.step(6.0, h), Error);
}

TEST(SceneJson, ASavedSceneLoadsBackIntoTheSameScene) {
  const fs::path d = temp_dir("scene_json");
  const fs::path raw = d / "v_16x12x8_uint8.raw";
  {
    std::ofstream out(raw, std::ios::binary);
    for (int i = 0; i < 16 * 12 * 8; ++i) out.put(char(i * 7 % 251));
  }
  SceneDesc o;
  o.volume.path = raw.string();
  o.tf = TransferFunction::parse_option("ramp:30:200");
  o.effect_overrides.shading = true;
  o.width = 320, o.height = 200;
  o.quality.ess = AutoOr<EssMode>{EssMode::Block};
  Scene s = load_scene(o, {});
  // What the viewer changes: the camera (not a round number), the table, the image size.
  s.camera.eye = {1.0 / 3.0, -40.123456789, 17.25};
  s.camera.up = {0.1, 0.2, 0.9746794344808963};
  TfModel m(s.tf, s.lo, s.hi);
  m.add(77.7, 0.3);
  m.set_colormap("inferno");
  s.tf = m.build();
  s.settings.width = 333, s.settings.height = 222;
  s.settings.sampling = 1.37;
  const std::string path = (d / "saved.json").string();
  app::write_text_file(path, to_json(describe(s, s.settings)).dump(2));
  const Scene t = load_scene(read_scene_file(path), {});
  EXPECT_EQ(t.input, fs::absolute(raw).lexically_normal().string());
  EXPECT_EQ(t.lo, s.lo);
  EXPECT_EQ(t.hi, s.hi);
  for (int a = 0; a < 3; ++a) {
    EXPECT_EQ(t.camera.eye[a], s.camera.eye[a]);
    EXPECT_EQ(t.camera.at[a], s.camera.at[a]);
    EXPECT_EQ(t.camera.up[a], s.camera.up[a]);
  }
  EXPECT_EQ(t.camera.fov_deg, s.camera.fov_deg);
  ASSERT_EQ(t.tf.points.size(), s.tf.points.size());
  for (size_t i = 0; i < s.tf.points.size(); ++i) {
    EXPECT_EQ(t.tf.points[i].value, s.tf.points[i].value);
    EXPECT_EQ(t.tf.points[i].rgba, s.tf.points[i].rgba);
  }
  EXPECT_EQ(t.lut, build_lut(s.tf, s.mapping, shader::kLutSize));
  EXPECT_EQ(t.settings.width, 333u);
  EXPECT_EQ(t.settings.height, 222u);
  EXPECT_EQ(t.settings.sampling, 1.37);
  EXPECT_EQ(t.settings.ess, EssMode::Block);
  EXPECT_TRUE(t.settings.effects.shading);
  EXPECT_EQ(t.settings.effects.ambient, s.settings.effects.ambient);
}

// Issue 33 item 4: the viewer's keyframes stay sorted with times increasing, and what they save
// is the timeline `movie --timeline` reads, each keyframe's look as it was kept.
TEST(Keyframes, AddRemoveMoveAndSaveTheTimelineMovieReads) {
  KeyframeList list;
  EXPECT_THROW(list.timeline(), Error);  // nothing to save or play
  Camera c;
  c.eye = {1, 2, 3}, c.at = {4, 5, 6}, c.up = {0, 0, 1}, c.fov_deg = 40;
  const TransferFunction ramp = TransferFunction::ramp(10, 200);
  Clip clip;
  clip.box = ClipBox{{{0, 5}, {1, 6}, {2, 7}}};
  EXPECT_EQ(list.add(keyframe_of(list.next_time(), c, ramp, {}, clip)), 0u);
  c.eye.x = 9;
  EXPECT_EQ(list.add(keyframe_of(list.next_time(), c, std::nullopt, {{2, {3.0, 4.0}}}, Clip{})), 1u);
  EXPECT_EQ(list.keys()[1].time, 1.0);
  EXPECT_EQ(list.add(keyframe_of(0.5, c, ramp, {}, clip)), 1u);  // between them
  EXPECT_EQ(list.add(keyframe_of(0.5, c, std::nullopt, {}, clip)), 1u);  // the same time: replaced
  EXPECT_EQ(list.keys().size(), 3u);
  EXPECT_FALSE(list.keys()[1].look.tf);
  EXPECT_THROW(list.set_time(0, 1.0), Error);  // keyframe 2's time
  EXPECT_THROW(list.set_time(0, -1), Error);
  EXPECT_THROW(list.remove(3), Error);
  EXPECT_EQ(list.set_time(0, 2.5), 2u);  // moved last
  EXPECT_EQ(list.keys()[0].time, 0.5);
  list.remove(0);
  ASSERT_EQ(list.keys().size(), 2u);
  // Saved and read back by the timeline parser: the same times and looks.
  const Timeline tl = timeline_from_json(nlohmann::json::parse(list.json_text()), ".", "saved");
  ASSERT_EQ(tl.keys.size(), 2u);
  EXPECT_EQ(tl.keys[0].time, 1.0);
  EXPECT_EQ(tl.keys[1].time, 2.5);
  EXPECT_EQ(tl.keys[0].look.camera.eye->x, 9.0);
  EXPECT_EQ(tl.keys[0].look.camera.eye->z, 3.0);
  EXPECT_EQ(tl.keys[0].look.camera.fov, 40.0);
  EXPECT_EQ(tl.keys[0].look.channels.looks.at(0).window, (std::pair{3.0, 4.0}));
  EXPECT_FALSE(tl.keys[0].look.clip.box);  // no clip box: no clip track there
  EXPECT_EQ(tl.keys[1].look.camera.eye->x, 1.0);
  EXPECT_EQ(tl.keys[1].look.camera.up->z, 1.0);
  EXPECT_EQ(tl.keys[1].look.tf->points.size(), 2u);
  EXPECT_EQ(tl.keys[1].look.tf->points[1].value, 200.0);
  EXPECT_EQ(tl.keys[1].look.clip.box, clip.box);
  // The replay's events for them, checked when read.
  const fs::path d = temp_dir("keyframes");
  const auto write = [&](const std::string& text) {
    std::ofstream(d / "k.json") << text;
    return (d / "k.json").string();
  };
  const auto events = read_replay(write(R"([{"type": "keyframe"}, {"type": "keyframe", "action": "time", "index": 1, "time": 2},
    {"type": "keyframe", "action": "remove", "index": 0}, {"type": "save_timeline", "path": "t.json"},
    {"type": "write_movie", "path": "m/%05d.png", "frames": 4}, {"type": "play"}, {"type": "overlays", "show": "axes,colorbar"}])"));
  ASSERT_EQ(events.size(), 7u);
  EXPECT_EQ(events[0].key, "add");
  EXPECT_EQ(events[0].time, -1);
  EXPECT_EQ(events[1].time, 2);
  EXPECT_EQ(events[2].key, "remove");
  EXPECT_EQ(events[4].index, 4);
  EXPECT_EQ(events[6].overlays, (OverlaySet{false, true, true}));
  for (const char* bad : {R"([{"type": "keyframe", "action": "move"}])", R"([{"type": "keyframe", "action": "time", "index": 0}])",
                          R"([{"type": "overlays", "show": "grid"}])", R"([{"type": "write_movie"}])",
                          R"([{"type": "keyframe", "time": -2}])"})
    EXPECT_THROW(read_replay(write(bad)), Error) << bad;
}
