// End-to-end tests of the viewer's window under Xvfb (the fixture: view_cli_fixture.hpp): the
// panel docked beside the image, frames drawn at a reduced resolution while moving enlarged
// smoothly and without stale edges, a lost display, bad replays and senseless values.
#include <gtest/gtest.h>

#include "view_cli_fixture.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;
using namespace sparsecast::test_support::view_cli;

namespace {

// Of the pairs of neighbouring lit pixels (along x and y) in columns [x0, x1) and rows [0, h) of a
// grab, the share that are identical: a frame enlarged k times by repeating pixels has at least
// (k - 1) / k of them identical (every pair inside a k x k block); enlarged with linear filtering,
// neighbours differ wherever the picture is not flat.
double identical_share(const std::vector<uint8_t>& g, unsigned gw, unsigned x0, unsigned x1, unsigned h, size_t& pairs) {
  auto at = [&](unsigned x, unsigned y) { return &g[(size_t(y) * gw + x) * 4]; };
  auto lit = [&](const uint8_t* p) { return p[0] + p[1] + p[2] > 60; };
  size_t same = 0;
  pairs = 0;
  for (unsigned y = 0; y + 1 < h; ++y)
    for (unsigned x = x0; x + 1 < x1; ++x) {
      const uint8_t* p = at(x, y);
      for (const uint8_t* q : {at(x + 1, y), at(x, y + 1)})
        if (lit(p) && lit(q)) ++pairs, same += p[0] == q[0] && p[1] == q[1] && p[2] == q[2];
    }
  return pairs ? double(same) / double(pairs) : 1.0;
}

// Pixels along the last row and the last column of the area [x0, x1) x [0, h) of a grab that are
// brighter (sum of R, G, B) than the pixel two inward by more than `by`: a line along the edge.
// A smoothly enlarged frame changes little over two pixels; what an older, larger frame left
// just past a small frame's texels (read by the linear blit) shows as such a line.
size_t edge_line_pixels(const std::vector<uint8_t>& g, unsigned gw, unsigned x0, unsigned x1, unsigned h, int by) {
  auto sum = [&](unsigned x, unsigned y) {
    const uint8_t* p = &g[(size_t(y) * gw + x) * 4];
    return int(p[0]) + p[1] + p[2];
  };
  size_t n = 0;
  for (unsigned x = x0; x < x1; ++x) n += sum(x, h - 1) > sum(x, h - 3) + by;
  for (unsigned y = 0; y < h; ++y) n += sum(x1 - 1, y) > sum(x1 - 3, y) + by;
  return n;
}

}  // namespace

// Issue 28 item 7: the panel is docked beside the image (never over it) and h hides it; frames
// drawn at a reduced resolution while moving are enlarged smoothly, not as a mosaic.
TEST_F(ViewCli, ThePanelIsDockedBesideTheImageAndMovingFramesAreEnlargedSmoothly) {
  XServer x(1);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  const pid_t viewer = start(x, R"({"events": [
    {"type": "wait_refined", "timeout": 90}, {"type": "screenshot", "path": "docked.png"},
    {"type": "mark", "name": "docked"}, {"type": "wait_file", "path": "grabbed0"},
    {"type": "key", "key": "h"}, {"after": 0.3, "type": "wait_refined", "timeout": 90},
    {"type": "screenshot", "path": "hidden.png"}, {"type": "mark", "name": "hidden"}, {"type": "wait_file", "path": "grabbed1"},
    {"type": "key", "key": "h"}, {"after": 0.3, "type": "wait_refined", "timeout": 90},
    {"type": "mark", "name": "drag"}, {"type": "drag", "from": [420, 200], "to": [560, 300], "duration": 5.0},
    {"type": "wait_refined", "timeout": 90}, {"type": "close"}]})");
  ASSERT_GT(viewer, 0);
  unsigned gw = 0, gh = 0, w = 0, h = 0;
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark docked", 120)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto docked_grab = grab(x, "docked_grab.png", gw, gh);
  std::ofstream(dir_ / "grabbed0") << "";
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark hidden", 120)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto hidden_grab = grab(x, "hidden_grab.png", gw, gh);
  std::ofstream(dir_ / "grabbed1") << "";
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark drag", 120)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // a third into the drag: moving frames
  const auto moving_grab = grab(x, "moving_grab.png", gw, gh);
  const int status = wait_for(viewer, 120);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 0) << err;
  EXPECT_EQ(err.find("validation error"), std::string::npos) << err;
  ASSERT_GE(gw, 640u);
  // Docked: the frame is the area right of the panel, and the window shows every pixel of it there.
  const auto docked = read_png_rgba8((dir_ / "docked.png").string(), w, h);
  EXPECT_EQ(w, 640u - panel_width(640));
  EXPECT_EQ(h, 480u);
  size_t lit_pixels = 0;
  for (size_t i = 0; i < docked.size(); i += 4) lit_pixels += docked[i] + docked[i + 1] > 20;
  EXPECT_GT(lit_pixels, 500u) << "the volume is not in the frame";
  EXPECT_EQ(not_shown(docked, w, h, docked_grab, gw, panel_width(640)), 0u) << "part of the picture is not shown (under the panel?)";
  // Hidden: the whole window is the image.
  const auto hidden = read_png_rgba8((dir_ / "hidden.png").string(), w, h);
  EXPECT_EQ(w, 640u);
  EXPECT_EQ(not_shown(hidden, w, h, hidden_grab, gw, 0), 0u) << "with the panel hidden the window does not show the frame";
  // Moving: the reduced frames (scale >= 2, from the log) enlarged without runs of repeated pixels.
  const std::string log = slurp((dir_ / "frames.jsonl").string());
  bool reduced = false;
  for (char k = '2'; k <= '8'; ++k) reduced |= log.find(std::string("\"scale\": ") + k + ",") != std::string::npos;
  EXPECT_TRUE(reduced) << "no frame was drawn at a reduced resolution";
  size_t pairs = 0;
  const double share = identical_share(moving_grab, gw, panel_width(640), 640, 480, pairs);
  EXPECT_GT(pairs, 2000u) << "too little of the volume in the moving grab";
  // Repeated pixels at the least enlargement (2) make >= 0.5 identical; linear made 0.0x here.
  EXPECT_LT(share, 0.25) << "the enlarged moving frame is a mosaic of repeated pixels";
  // Nor with a line of the last full-size frame along the area's bottom and right edges.
  const size_t line = edge_line_pixels(moving_grab, gw, panel_width(640), 640, 480, 24);
  std::printf("moving grab: %zu of the edge pixels brighter than two inward\n", line);
  EXPECT_LT(line, 8u) << "a line along the bottom or right edge of the enlarged moving frame";
}

TEST_F(ViewCli, ALostDisplayEndsWithOneLineAndNoHang) {
  XServer x(1);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  // A long drag: the X server is killed while frames are drawn and presented.
  const pid_t viewer = start(x, R"({"events": [{"type": "mark", "name": "up"},
    {"type": "drag", "from": [300, 240], "to": [600, 240], "duration": 60}]})");
  ASSERT_GT(viewer, 0);
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark up", 90)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(800));
  x.stop();
  const int status = wait_for(viewer, 30);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 1) << "-1: a signal (crash), -2: a hang\n" << err;
  // The last line says what happened, and it is the only error line.
  const size_t last = err.find_last_of('\n', err.size() - 2);
  const std::string line = err.substr(last == std::string::npos ? 0 : last + 1);
  EXPECT_NE(line.find("sparsecast: error:"), std::string::npos) << err;
  EXPECT_TRUE(line.find("X display") != std::string::npos || line.find("surface") != std::string::npos) << err;
  EXPECT_EQ(err.find("sparsecast: error:"), err.rfind("sparsecast: error:")) << err;
  // The frames log was committed, not left as a temporary.
  EXPECT_TRUE(fs::exists(dir_ / "frames.jsonl"));
}

TEST_F(ViewCli, BadReplayAndNoDisplayAreOneLineErrors) {
  std::ofstream(dir_ / "bad.json") << R"({"events": [{"type": "drag", "from": [1, 2]}]})";
  CommandResult r = run_sparsecast("view " + volume_.string() + " --replay " + (dir_ / "bad.json").string(), dir_, "DISPLAY=:1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("event 0: to must be [x, y]"), std::string::npos) << r.err;
  r = run_sparsecast("view " + volume_.string(), dir_, "-u DISPLAY");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("cannot open a window"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("xvfb-run"), std::string::npos) << r.err;
}

// Issue 27: every replay wait times out in every window state (a minimised window too), and
// the options and events that made no sense are refused by name before a window opens.
TEST_F(ViewCli, AWaitTimesOutWhileMinimisedAndSenselessValuesAreRefused) {
  XServer x(0);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t viewer = start(x, R"([{"type": "minimise"}, {"type": "wait_refined", "timeout": 3}])");
  ASSERT_GT(viewer, 0);
  const int status = wait_for(viewer, 60);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 1) << "-2: still running after 60 s\n" << err;
  EXPECT_NE(err.find("not refined within 3 s"), std::string::npos) << err;
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);

  const auto refused = [&](const std::string& events, const std::string& extra, const std::string& words) {
    std::ofstream(dir_ / "e.json") << events;
    // Under `timeout`: before the fix, --exit-after nan ran until killed (124 here).
    const CommandResult r = run_shell("timeout 30 env " + x.env() + " " + SPARSECAST_EXE + " view " + volume_.string() +
                                      " --replay " + (dir_ / "e.json").string() + extra, dir_);
    EXPECT_EQ(r.exit_code, 1) << extra << ": " << r.err;
    EXPECT_NE(r.err.find(words), std::string::npos) << extra << ": " << r.err;
  };
  for (const char* bad : {"nan", "inf", "0", "-1", "1e7"})
    refused("[]", std::string(" --exit-after ") + bad, "--exit-after must be a positive number of seconds");
  refused(R"([{"type": "resize", "size": [4096, 4096]}])", "", "event 0: size 4096x4096 is beyond the viewer's window cap");
  refused("[]", " --window 4096x4096", "--window 4096x4096 is beyond the viewer's window cap");
  refused(R"([{"type": "camera", "fov": 40}])", "", "event 0: a camera event needs eye and at (eye is missing)");
  refused(R"([{"type": "camera", "eye": [1, 2, 3]}])", "", "event 0: a camera event needs eye and at (at is missing)");
}
