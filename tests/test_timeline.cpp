// The movie's frames (scene/timeline.hpp, issue 33): turntable cameras, orbit + slerp between
// keyframe cameras, tables mixed, the timeline file's parser and its errors.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "scene/timeline.hpp"
#include "util/error.hpp"

namespace {

using namespace sparsecast;

Camera cam(Vec3 eye, Vec3 at, Vec3 up) {
  Camera c;
  c.eye = eye, c.at = at, c.up = up;
  return c;
}

void expect_near(Vec3 a, Vec3 b, double tol = 1e-9) {
  EXPECT_NEAR(a.x, b.x, tol);
  EXPECT_NEAR(a.y, b.y, tol);
  EXPECT_NEAR(a.z, b.z, tol);
}

TEST(Timeline, TurntableTurnsAboutUpThroughTheTarget) {
  const Camera base = cam({10, 0, 3}, {0, 0, 3}, {0, 0, 1});
  EXPECT_EQ(turntable_camera(base, 360, 0, 8).eye.x, 10.0);  // frame 0 is the scene's camera
  expect_near(turntable_camera(base, 360, 2, 8).eye, {0, 10, 3});   // a quarter of a full turn of 8
  expect_near(turntable_camera(base, 360, 4, 8).eye, {-10, 0, 3});
  expect_near(turntable_camera(base, 90, 3, 4).eye, {0, 10, 3});    // not a full turn: ends on 90
  const Camera c = turntable_camera(base, 360, 3, 8);
  EXPECT_NEAR(length(c.eye - c.at), 10.0, 1e-12);
  expect_near(c.up, base.up, 0);
  // An up axis off the view's perpendicular still turns about it: the height along up stays.
  const Camera tilted = cam({5, 5, 5}, {0, 0, 0}, {0, 1, 0});
  for (unsigned k = 0; k < 6; ++k) EXPECT_NEAR(turntable_camera(tilted, 360, k, 6).eye.y, 5.0, 1e-12);
}

TEST(Timeline, CamerasOrbitAboutTheTargetAndSlerp) {
  const Camera a = cam({10, 0, 0}, {0, 0, 0}, {0, 0, 1}), b = cam({0, 20, 0}, {0, 0, 0}, {0, 0, 1});
  const Camera m = interpolate_camera(a, b, 0.5);
  // Half way: the direction half way round (45 degrees), the distance half way (15), up kept.
  expect_near(m.eye, Vec3{1, 1, 0} * (15 / std::sqrt(2.0)));
  expect_near(m.up, {0, 0, 1});
  EXPECT_EQ(interpolate_camera(a, b, 0).eye.x, 10.0);  // the keyframes themselves, exactly
  EXPECT_EQ(interpolate_camera(a, b, 1).eye.y, 20.0);
  // The target moves linearly; the eye keeps its offset's turn about it.
  const Camera c = cam({10, 0, 0}, {0, 0, 0}, {0, 0, 1}), d = cam({14, 4, 0}, {4, 4, 0}, {0, 0, 1});
  expect_near(interpolate_camera(c, d, 0.25).at, {1, 1, 0});
  expect_near(interpolate_camera(c, d, 0.25).eye, {11, 1, 0});
  // Up turns too (a roll of 90 degrees about the view: 45 half way).
  const Camera r = cam({10, 0, 0}, {0, 0, 0}, {0, 1, 0});
  expect_near(interpolate_camera(a, r, 0.5).up, Vec3{0, 1, 1} / std::sqrt(2.0));
}

TEST(Timeline, TablesMixPointByPointOrAtTheUnionOfValues) {
  TransferFunction a, b, c;
  a.points = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 1}}};
  b.points = {{50, {1, 0, 0, 0}}, {150, {1, 0, 0, 0.5}}};
  const TransferFunction m = interpolate_table(a, b, 0.5);
  ASSERT_EQ(m.points.size(), 2u);
  EXPECT_DOUBLE_EQ(m.points[0].value, 25);
  EXPECT_DOUBLE_EQ(m.points[1].rgba[3], 0.75);
  c.points = {{0, {0, 0, 0, 0}}, {50, {0, 0, 0, 1}}, {100, {0, 0, 0, 0}}};
  const TransferFunction u = interpolate_table(a, c, 0.5);
  ASSERT_EQ(u.points.size(), 3u);  // values 0, 50, 100
  EXPECT_DOUBLE_EQ(u.points[1].rgba[3], 0.5 * 0.5 + 0.5 * 1.0);
  EXPECT_DOUBLE_EQ(u.evaluate(50)[3], 0.75);
}

TEST(Timeline, TracksInterpolateBetweenTheKeyframesThatGiveThem) {
  const auto doc = nlohmann::json::parse(R"({"keyframes": [
      {"time": 0, "transfer_function": {"points": [[0, 1, 1, 1, 0], [10, 1, 1, 1, 1]]}},
      {"time": 1, "clip": {"box": [[0, 8], [0, 8], [0, 8]]}},
      {"time": 3, "transfer_function": {"points": [[20, 1, 1, 1, 0], [30, 1, 1, 1, 1]]},
       "clip": {"box": [[0, 4], [0, 8], [0, 8]]}}]})");
  const Timeline tl = timeline_from_json(doc, ".", "test");
  ASSERT_EQ(tl.keys.size(), 3u);
  EXPECT_DOUBLE_EQ(tl.duration(), 3);
  FrameLook base;
  base.camera = cam({1, 0, 0}, {0, 0, 0}, {0, 0, 1});
  const std::vector<std::optional<Camera>> cameras(3);
  const FrameLook at2 = timeline_look(tl, cameras, 2.0, base);
  ASSERT_TRUE(at2.tf && at2.clip && at2.clip->box);
  EXPECT_DOUBLE_EQ(at2.tf->points[0].value, 20 * 2.0 / 3);  // the table between keyframes 0 and 2
  EXPECT_DOUBLE_EQ((*at2.clip->box)[0][1], 6);              // the clip between keyframes 1 and 2
  const FrameLook before = timeline_look(tl, cameras, 0.5, base);
  EXPECT_DOUBLE_EQ((*before.clip->box)[0][1], 8);  // held before its first keyframe
  EXPECT_EQ(before.camera.eye.x, 1.0);             // no camera track: the scene's
  EXPECT_DOUBLE_EQ(timeline_look(tl, cameras, 3.0, base).tf->points[0].value, 20);
  EXPECT_DOUBLE_EQ(frame_time(tl, 2, 4), 2.0);
}

TEST(Timeline, BadFilesAreOneLineErrors) {
  for (const char* bad : {R"({"keyframes": []})", R"({"frames": []})", R"([1])",
                          R"({"keyframes": [{"camera": {}}]})",
                          R"({"keyframes": [{"time": 1}, {"time": 1}]})",
                          R"({"keyframes": [{"time": -1}]})",
                          R"({"keyframes": [{"time": 0, "effects": {}}]})",
                          R"({"keyframes": [{"time": 0, "camera": {"fov": 500}}]})",
                          R"({"keyframes": [{"time": 0, "clip": {"box": [[2, 1], [0, 1], [0, 1]]}}]})",
                          R"({"keyframes": [{"time": 0, "channels": [{"index": 0, "color": [1, 0, 0]}]}]})"}) {
    try {
      timeline_from_json(nlohmann::json::parse(bad), ".", "t");
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
    }
  }
}

}  // namespace
