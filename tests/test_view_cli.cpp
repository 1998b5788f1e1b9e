// End-to-end tests of `sparsecast view` under Xvfb, driven by --replay as a person would drive it
// with the mouse, with the window's pixels read back through the X server (`import -window root`).
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "zarr_v3_fixture.hpp"
#include "core/image.hpp"

extern char** environ;

namespace fs = std::filesystem;
using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

bool have(const char* program) { return std::system((std::string("command -v ") + program + " >/dev/null 2>&1").c_str()) == 0; }

pid_t spawn_shell(const std::string& command) {
  pid_t pid = 0;
  const char* argv[] = {"/bin/sh", "-c", command.c_str(), nullptr};
  if (posix_spawn(&pid, "/bin/sh", nullptr, nullptr, const_cast<char**>(argv), environ) != 0) return -1;
  return pid;
}

// Exit status of `pid` within `seconds` (-1: ended by a signal; -2: still running, then killed).
int wait_for(pid_t pid, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  for (;;) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    if (std::chrono::steady_clock::now() > end) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      return -2;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

bool wait_for_text(const fs::path& file, const std::string& text, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (slurp(file.string()).find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// An X server of our own: a display number from the process id (parallel tests do not meet),
// moving on past numbers whose lock file exists (a server of someone else's).
struct XServer {
  int display = 0;
  pid_t pid = -1;
  explicit XServer(int offset) {
    for (int attempt = 0; attempt < 20 && pid < 0; ++attempt) {
      display = 100 + int(getpid() % 400) * 2 + offset + attempt * 1000;
      if (fs::exists("/tmp/.X" + std::to_string(display) + "-lock")) continue;
      pid = spawn_shell("exec Xvfb :" + std::to_string(display) + " -screen 0 1280x1024x24 -nolisten tcp >/dev/null 2>&1");
    }
    const std::string socket = "/tmp/.X11-unix/X" + std::to_string(display);
    for (int i = 0; i < 200 && pid > 0 && !fs::exists(socket); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  // Started and still running, its socket there.
  bool up() const {
    return pid > 0 && waitpid(pid, nullptr, WNOHANG) == 0 && fs::exists("/tmp/.X11-unix/X" + std::to_string(display));
  }
  std::string env() const { return "DISPLAY=:" + std::to_string(display); }
  void stop() {
    if (pid > 0) kill(pid, SIGTERM), waitpid(pid, nullptr, 0);
    pid = -1;
  }
  ~XServer() { stop(); }
};

class ViewCli : public ::testing::Test {
 protected:
  void SetUp() override {
#ifndef SPARSECAST_HAVE_VIEWER
    GTEST_SKIP() << "this sparsecast was built without the viewer (needs libglfw3-dev, libimgui-dev, libx11-dev)";
#endif
    if (!have("Xvfb") || !have("import")) GTEST_SKIP() << "Xvfb or ImageMagick's import is not installed (tools/setup.sh installs them)";
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    ASSERT_EQ(run_sparsecast("synth --shape blobs --dims 96x80x64 --occupancy 0.08 -o " + (dir_ / "b_96x80x64_uint8.raw").string(), dir_).exit_code, 0);
    ASSERT_EQ(run_sparsecast("convert " + (dir_ / "b_96x80x64_uint8.raw").string() + " -o " + volume_.string() + " --pyramid max", dir_).exit_code, 0);
  }
  // Runs the viewer in the background on `x` with a replay file of `events`.
  pid_t start(const XServer& x, const std::string& events, const std::string& extra = "") {
    std::ofstream(dir_ / "events.json") << events;
    return spawn_shell("cd " + dir_.string() + " && exec env " + x.env() + " SPARSECAST_VALIDATION=1 " + SPARSECAST_EXE +
                       " view " + volume_.string() + " --tf ramp:60:255 --shading on --window 640x480 --replay events.json" +
                       " --frames-log frames.jsonl " + extra + " >out.txt 2>err.txt");
  }
  std::vector<uint8_t> grab(const XServer& x, const std::string& name, unsigned& w, unsigned& h) {
    const std::string png = (dir_ / name).string();
    EXPECT_EQ(std::system(("import -display :" + std::to_string(x.display) + " -window root " + png).c_str()), 0);
    return read_png_rgba8(png, w, h);
  }
  fs::path dir_ = fs::path(::testing::TempDir()) / ("view_cli_" + std::to_string(getpid()));
  fs::path volume_ = dir_ / "b.scv";
};

// The docked panel's width in a window `w` wide (view/viewer_impl.hpp: 320, at most half).
unsigned panel_width(unsigned w) { return std::min(320u, w / 2); }

// Pixels of the window's volume area (right of the panel, inside the 640x480 window at 0,0) that
// are not black, and how many differ between two grabs.
size_t lit(const std::vector<uint8_t>& p, unsigned w) {
  size_t n = 0;
  for (unsigned y = 0; y < 480; ++y)
    for (unsigned x = 360; x < 640; ++x) n += p[(size_t(y) * w + x) * 4] + p[(size_t(y) * w + x) * 4 + 1] > 20;
  return n;
}
size_t differing(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b, unsigned w) {
  size_t n = 0;
  for (unsigned y = 0; y < 480; ++y)
    for (unsigned x = 360; x < 640; ++x)
      for (int c = 0; c < 3; ++c) {
        const size_t i = (size_t(y) * w + x) * 4 + c;
        if (std::abs(int(a[i]) - int(b[i])) > 8) {
          ++n;
          break;
        }
      }
  return n;
}

}  // namespace

TEST_F(ViewCli, ReplayedDragAndTableEditChangeThePictureAndTheSavedSceneRendersTheSameBits) {
  XServer x(0);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  const pid_t viewer = start(x, R"({"events": [
    {"type": "wait_refined", "timeout": 90}, {"type": "mark", "name": "before"}, {"type": "wait_file", "path": "grabbed0"},
    {"type": "drag", "from": [500, 240], "to": [600, 260], "duration": 1.0},
    {"type": "wait_refined", "timeout": 90}, {"type": "mark", "name": "dragged"}, {"type": "wait_file", "path": "grabbed1"},
    {"type": "tf", "points": [[100, 0], [255, 1]], "colormap": "inferno"},
    {"type": "wait_refined", "timeout": 90}, {"type": "mark", "name": "edited"}, {"type": "wait_file", "path": "grabbed2"},
    {"type": "wheel", "steps": 2}, {"type": "clip", "box": [[0, 96], [0, 80], [8, 56]]}, {"type": "blend", "mode": "iso:150"},
    {"type": "wait_refined", "timeout": 90},
    {"type": "screenshot", "path": "final.png"}, {"type": "save_scene", "path": "final.json"},
    {"type": "mark", "name": "final"}, {"type": "wait_file", "path": "grabbed3"},
    {"type": "close"}]})");
  ASSERT_GT(viewer, 0);
  unsigned w = 0, h = 0;
  std::vector<uint8_t> shots[4];
  const char* marks[4] = {"mark before", "mark dragged", "mark edited", "mark final"};
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(wait_for_text(dir_ / "out.txt", marks[i], 120)) << slurp((dir_ / "err.txt").string());
    // The viewer presents frames while it waits: a few of them after the mark, then the grab.
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    shots[i] = grab(x, "grab" + std::to_string(i) + ".png", w, h);
    ASSERT_GE(w, 640u);
    std::ofstream(dir_ / ("grabbed" + std::to_string(i))) << "";
  }
  const int status = wait_for(viewer, 120);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 0) << err;  // the replay's close: exit 0
  EXPECT_EQ(err.find("validation error"), std::string::npos) << err;
  EXPECT_GT(lit(shots[0], w), 500u) << "the volume is not visible in the window";
  EXPECT_GT(differing(shots[0], shots[1], w), 200u) << "the drag did not change the picture";
  EXPECT_GT(differing(shots[1], shots[2], w), 200u) << "the table edit did not change the picture";
  EXPECT_GT(differing(shots[2], shots[3], w), 200u) << "the wheel, clip and iso surface did not change the picture";
  // The viewer's refined frame (a wheel step, then refined: a camera change is not refined until
  // it is drawn and re-planned), rendered again from the scene it saved: the same bits.
  const CommandResult r = run_sparsecast("render --scene " + (dir_ / "final.json").string() + " -o " + (dir_ / "again.png").string(), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned w1, h1, w2, h2;
  const auto viewed = read_png_rgba8((dir_ / "final.png").string(), w1, h1);
  const auto again = read_png_rgba8((dir_ / "again.png").string(), w2, h2);
  EXPECT_EQ(w1, 640u - panel_width(640));  // the image area: the window right of the docked panel
  EXPECT_EQ(h1, 480u);
  EXPECT_EQ(w1, w2);
  EXPECT_EQ(h1, h2);
  EXPECT_TRUE(viewed == again) << "render --scene differs from the viewer's frame";
  EXPECT_NE(slurp((dir_ / "final.json").string()).find("\"box\""), std::string::npos) << "the clip box was not saved";
  EXPECT_NE(slurp((dir_ / "final.json").string()).find("\"iso:150\""), std::string::npos) << "the iso blend was not saved";
  // The window shows that frame, all of it, right of the panel.
  size_t off = 0;
  const unsigned x0 = panel_width(640);
  for (unsigned yy = 0; yy < 480; ++yy)
    for (unsigned xx = 0; xx < w1; ++xx)
      for (int c = 0; c < 3; ++c) off += shots[3][(size_t(yy) * w + xx + x0) * 4 + c] != viewed[(size_t(yy) * w1 + xx) * 4 + c];
  EXPECT_EQ(off, 0u) << "the window does not show the frame the screenshot wrote";
  // One log line per frame, and the marks.
  const std::string log = slurp((dir_ / "frames.jsonl").string());
  EXPECT_NE(log.find("\"mark\":\"edited\""), std::string::npos);
  EXPECT_NE(log.find("\"refined\": true"), std::string::npos);
}

// Issue 29: the viewer opens any input convert reads, read whole: SetUp's volume as a NIfTI
// (nibabel), a TIFF stack (tifffile), a NRRD, a Zarr v2 array and an OME-Zarr 0.4 group of two
// levels (zarr-python) and a sharded Zarr v3 array (zarr_v3_fixture.hpp); each one's refined
// frame is what render draws from the scene the viewer saved (InputsCli: and render of each is
// render of its converted .scv).
TEST_F(ViewCli, OpensEveryInputFormatAndItsFrameIsWhatRenderDraws) {
  if (const std::string why = python_missing({"numpy", "nibabel", "tifffile", "zarr"}); !why.empty()) GTEST_SKIP() << why;
  const std::string raw = (dir_ / "b_96x80x64_uint8.raw").string();
  ASSERT_TRUE(run_python(R"PY(
import os, sys, numpy as np, nibabel as nib, tifffile, zarr
d = np.fromfile(sys.argv[1], np.uint8).reshape(64, 80, 96)
p = lambda name: os.path.join(sys.argv[2], name)
nib.save(nib.Nifti1Image(np.asfortranarray(d.transpose(2, 1, 0)), np.diag([1.0, 1.0, 1.5, 1.0])), p("b.nii.gz"))
tifffile.imwrite(p("b.tif"), d, photometric="minisblack")
with open(p("b.nrrd"), "wb") as f:
    f.write(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 96 80 64\nspacings: 1 1 1.5\nencoding: raw\n\n" + d.tobytes())
z = zarr.open(p("b.zarr"), mode="w", shape=d.shape, chunks=(16, 32, 32), dtype=d.dtype)
z[...] = d
g = zarr.open_group(p("b.ome.zarr"), mode="w")
g.create_dataset("0", data=d, chunks=(16, 32, 32))
g.create_dataset("1", data=d[::2, ::2, ::2], chunks=(16, 32, 32))
g.attrs["multiscales"] = [{"version": "0.4", "name": "b",
    "axes": [{"name": a, "type": "space", "unit": "micrometer"} for a in "zyx"],
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.5, 1.0, 1.0]}]},
                 {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [3.0, 2.0, 2.0]}]}]}]
)PY", {raw, dir_.string()}));
  {
    const std::string bytes = slurp(raw);
    V3Spec v3;
    v3.shape = {64, 80, 96}, v3.chunk = {32, 32, 64}, v3.inner = {16, 16, 32};
    v3.data_type = "uint8", v3.sample = 1;
    v3.codec.kind = zarr::Compressor::Zstd;
    v3.codec.level = 3;
    write_v3_array(dir_ / "b3.zarr", v3, std::vector<uint8_t>(bytes.begin(), bytes.end()));
  }
  XServer x(1);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  for (const char* name : {"b.nii.gz", "b.tif", "b.nrrd", "b.zarr", "b.ome.zarr", "b3.zarr"}) {
    SCOPED_TRACE(name);
    volume_ = dir_ / name;
    const pid_t viewer = start(x, R"([{"type": "wait_refined", "timeout": 90}, {"type": "screenshot", "path": "in.png"},
      {"type": "save_scene", "path": "in.json"}, {"type": "close"}])");
    ASSERT_GT(viewer, 0);
    const int status = wait_for(viewer, 120);
    const std::string err = slurp((dir_ / "err.txt").string());
    ASSERT_EQ(status, 0) << err;
    EXPECT_EQ(err.find("validation error"), std::string::npos) << err;
    const CommandResult r = run_sparsecast("render --scene " + (dir_ / "in.json").string() + " -o " + (dir_ / "again.png").string(), dir_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    unsigned w1, h1, w2, h2;
    const auto viewed = read_png_rgba8((dir_ / "in.png").string(), w1, h1);
    const auto again = read_png_rgba8((dir_ / "again.png").string(), w2, h2);
    EXPECT_EQ(w1, w2);
    EXPECT_EQ(h1, h2);
    EXPECT_TRUE(viewed == again) << "render --scene differs from the viewer's frame";
    size_t lit_pixels = 0;
    for (size_t i = 0; i < viewed.size(); i += 4) lit_pixels += viewed[i] + viewed[i + 1] > 20;
    EXPECT_GT(lit_pixels, 500u) << "the volume is not visible in the viewer's frame";
    EXPECT_NE(slurp((dir_ / "in.json").string()).find(name), std::string::npos) << "the saved scene names another volume";
  }
}

TEST_F(ViewCli, ResizeAndMinimiseKeepDrawingAndQuitExitsZero) {
  XServer x(0);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  const pid_t viewer = start(x, R"({"events": [
    {"type": "wait_refined", "timeout": 90}, {"type": "resize", "size": [400, 300]},
    {"after": 0.5, "type": "wait_refined", "timeout": 90}, {"type": "screenshot", "path": "small.png"},
    {"type": "minimise"}, {"type": "mark", "name": "minimised", "hold": 1}, {"type": "restore"},
    {"type": "resize", "size": [520, 360]}, {"after": 0.5, "type": "wait_refined", "timeout": 90},
    {"type": "screenshot", "path": "restored.png"}, {"type": "mark", "name": "restored"},
    {"type": "wait_file", "path": "grabbed"}, {"type": "key", "key": "q"}]})");
  ASSERT_GT(viewer, 0);
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark restored", 120)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  unsigned gw = 0, gh = 0;
  const auto grabbed = grab(x, "restored_grab.png", gw, gh);
  std::ofstream(dir_ / "grabbed") << "";
  // The resized window shows the volume again (not the black of a swapchain re-created empty).
  size_t lit_after = 0;
  for (unsigned yy = 0; yy < 360; ++yy)
    for (unsigned xx = 360; xx < 520; ++xx) lit_after += grabbed[(size_t(yy) * gw + xx) * 4] + grabbed[(size_t(yy) * gw + xx) * 4 + 1] > 20;
  EXPECT_GT(lit_after, 200u) << "nothing drawn after the resize";
  const int status = wait_for(viewer, 120);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 0) << err;
  EXPECT_EQ(err.find("validation error"), std::string::npos) << err;
  unsigned w = 0, h = 0;
  read_png_rgba8((dir_ / "small.png").string(), w, h);
  EXPECT_EQ(w, 400u - panel_width(400));  // the image area beside the docked panel
  EXPECT_EQ(h, 300u);
  read_png_rgba8((dir_ / "restored.png").string(), w, h);
  EXPECT_EQ(w, 520u - panel_width(520));
  EXPECT_EQ(h, 360u);
}

namespace {

// Pixels of `frame` (fw x fh RGBA) that differ from the window grab `g` (gw wide) placed at x0.
size_t not_shown(const std::vector<uint8_t>& frame, unsigned fw, unsigned fh, const std::vector<uint8_t>& g, unsigned gw,
                 unsigned x0) {
  size_t n = 0;
  for (unsigned y = 0; y < fh; ++y)
    for (unsigned x = 0; x < fw; ++x)
      for (int c = 0; c < 3; ++c)
        if (frame[(size_t(y) * fw + x) * 4 + c] != g[(size_t(y) * gw + x + x0) * 4 + c]) {
          ++n;
          break;
        }
  return n;
}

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

namespace {

// Pixels (of w x h RGBA) whose colour differs by more than 8 in some channel.
size_t changed(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
  size_t n = 0;
  for (size_t i = 0; i + 3 < std::min(a.size(), b.size()); i += 4)
    for (int c = 0; c < 3; ++c)
      if (std::abs(int(a[i + c]) - int(b[i + c])) > 8) {
        ++n;
        break;
      }
  return n + (a.size() > b.size() ? a.size() - b.size() : b.size() - a.size()) / 4;
}

}  // namespace

// Issue 28 item 7: on a brick file of three channels, the panel's channel list, blend mode and
// clip box (driven by the replay's channel, blend and clip events, through the functions the
// widgets call) each change the picture; refused edits say why and change nothing; the scene
// saved at the end (a hidden channel, a recoloured one, an edited table, the blend, the clip)
// renders with `render --scene` to the viewer's frame, bit for bit, and the window shows it.
TEST_F(ViewCli, ChannelsBlendAndClipEachChangeThePictureAndTheSavedSceneRendersTheSameBits) {
  const char* shapes[] = {"shells", "blobs", "noise"};
  std::string inputs;
  for (const char* shape : shapes) {
    const std::string raw = (dir_ / (std::string(shape) + "_48x40x32_uint8.raw")).string();
    ASSERT_EQ(run_sparsecast(std::string("synth --shape ") + shape + " --dims 48x40x32 --occupancy 0.15 -o " + raw, dir_).exit_code, 0);
    inputs += raw + " ";
  }
  const std::string three = (dir_ / "three.scv").string();
  const CommandResult c = run_sparsecast("convert " + inputs + "-o " + three, dir_);
  ASSERT_EQ(c.exit_code, 0) << c.err;
  XServer x(0);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  std::ofstream(dir_ / "channels.json") << R"({"events": [
    {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "c0.png"},
    {"type": "channel", "channel": 1, "visible": false}, {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "c1.png"},
    {"type": "blend", "mode": "composite"}, {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "c2.png"},
    {"type": "clip", "box": [[0, 24], [0, 40], [0, 32]]}, {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "c3.png"},
    {"type": "channel", "channel": 0, "visible": false}, {"type": "channel", "channel": 2, "visible": false},
    {"type": "channel", "channel": 0, "visible": true}, {"type": "channel", "channel": 7, "visible": true},
    {"type": "channel", "channel": 2, "color": [1, 0.5, 0], "window": [20, 200], "gamma": 2},
    {"type": "tf", "channel": 0, "points": [[40, 0], [250, 0.9]]},
    {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "final.png"}, {"type": "save_scene", "path": "final.json"},
    {"type": "mark", "name": "final"}, {"type": "wait_file", "path": "grabbed"}, {"type": "close"}]})";
  const pid_t viewer = spawn_shell("cd " + dir_.string() + " && exec env " + x.env() + " SPARSECAST_VALIDATION=1 " +
                                   SPARSECAST_EXE + " view " + three + " --window 400x300 --replay channels.json" +
                                   " >out.txt 2>err.txt");
  ASSERT_GT(viewer, 0);
  ASSERT_TRUE(wait_for_text(dir_ / "out.txt", "mark final", 90)) << slurp((dir_ / "err.txt").string());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  unsigned gw = 0, gh = 0;
  const auto grabbed = grab(x, "final_grab.png", gw, gh);
  std::ofstream(dir_ / "grabbed") << "";
  const int status = wait_for(viewer, 60);
  const std::string err = slurp((dir_ / "err.txt").string());
  EXPECT_EQ(status, 0) << err;
  EXPECT_EQ(err.find("validation error"), std::string::npos) << err;
  // Refused, each with its reason: the last drawn channel hidden, a channel not in the list.
  EXPECT_NE(err.find("at least one channel is drawn"), std::string::npos) << err;
  EXPECT_NE(err.find("channel 7 is not in the list"), std::string::npos) << err;
  unsigned w = 0, h = 0;
  std::vector<uint8_t> shot[4];
  for (int i = 0; i < 4; ++i) {
    shot[i] = read_png_rgba8((dir_ / ("c" + std::to_string(i) + ".png")).string(), w, h);
    EXPECT_EQ(w, 400u - panel_width(400));
    EXPECT_EQ(h, 300u);
  }
  size_t lit_pixels = 0;
  for (size_t i = 0; i < shot[0].size(); i += 4) lit_pixels += shot[0][i] + shot[0][i + 1] + shot[0][i + 2] > 30;
  EXPECT_GT(lit_pixels, 2000u) << "the three channels are not visible";
  EXPECT_GT(changed(shot[0], shot[1]), 300u) << "hiding a channel did not change the picture";
  EXPECT_GT(changed(shot[1], shot[2]), 300u) << "the blend mode did not change the picture";
  EXPECT_GT(changed(shot[2], shot[3]), 300u) << "the clip box did not change the picture";
  // The saved scene: what the list held, and `render --scene` draws the viewer's frame.
  const auto scene = nlohmann::json::parse(slurp((dir_ / "final.json").string()));
  EXPECT_EQ(scene["shown_channels"], nlohmann::json::parse("[0, 2]")) << scene.dump();
  EXPECT_EQ(scene["blend"], "composite");
  EXPECT_EQ(scene["clip"]["box"][0][1], 24.0);
  ASSERT_EQ(scene["channels"].size(), 3u);  // the hidden channel's look too
  EXPECT_EQ(scene["channels"][2]["gamma"], 2.0);
  EXPECT_TRUE(scene["channels"][0].contains("transfer_function")) << "the edited table was not saved";
  const CommandResult r = run_sparsecast("render --scene " + (dir_ / "final.json").string() + " -o " + (dir_ / "again.png").string(), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned w2 = 0, h2 = 0;
  const auto viewed = read_png_rgba8((dir_ / "final.png").string(), w, h);
  const auto again = read_png_rgba8((dir_ / "again.png").string(), w2, h2);
  EXPECT_EQ(w, w2);
  EXPECT_EQ(h, h2);
  EXPECT_TRUE(viewed == again) << "render --scene differs from the viewer's frame";
  EXPECT_GT(changed(shot[3], viewed), 300u) << "the colour, window, gamma and table edits did not change the picture";
  ASSERT_GE(gw, 400u);
  EXPECT_EQ(not_shown(viewed, w, h, grabbed, gw, panel_width(400)), 0u) << "the window does not show the frame";
}

// A streamed brick file whose blend mode becomes minip: the engine planned its bricks by the
// transparent rule (empty bricks left out), which minip cannot skip (SkipRule::Opaque: an empty
// block is what a minimum sees), so the viewer starts it over by the new rule; the frame equals
// every voxel read (`--ess none`, dense).
TEST_F(ViewCli, ABlendModeThatSkipsByAnotherRuleStreamsTheBricksItNeeds) {
  const std::string raw = (dir_ / "sparse_128x128x64_uint8.raw").string(), scv = (dir_ / "sparse.scv").string();
  ASSERT_EQ(run_sparsecast("synth --shape blobs --dims 128x128x64 --occupancy 0.005 -o " + raw, dir_).exit_code, 0);
  ASSERT_EQ(run_sparsecast("convert " + raw + " -o " + scv + " --pyramid max", dir_).exit_code, 0);
  XServer x(1);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  std::ofstream(dir_ / "minip.json") << R"([{"type": "wait_refined", "timeout": 60}, {"type": "blend", "mode": "minip"},
    {"type": "wait_refined", "timeout": 60}, {"type": "screenshot", "path": "minip.png"},
    {"type": "save_scene", "path": "minip_scene.json"}, {"type": "close"}])";
  const pid_t viewer = spawn_shell("cd " + dir_.string() + " && exec env " + x.env() + " " + SPARSECAST_EXE + " view " + scv +
                                   " --tf ramp:60:255 --window 320x240 --replay minip.json >out.txt 2>err.txt");
  ASSERT_GT(viewer, 0);
  const int status = wait_for(viewer, 90);
  const std::string err = slurp((dir_ / "err.txt").string());
  ASSERT_EQ(status, 0) << err;
  // Started with some bricks left out (the transparent rule), then every brick (the opaque one).
  std::vector<std::pair<long, long>> plans;  // (needed, of)
  const std::regex note("([0-9]+) of ([0-9]+) bricks resident \\(([0-9]+) needed\\)");
  for (std::sregex_iterator it(err.begin(), err.end(), note), end; it != end; ++it)
    plans.push_back({std::stol((*it)[3]), std::stol((*it)[2])});
  ASSERT_GE(plans.size(), 2u) << err;
  EXPECT_LT(plans.front().first, plans.front().second) << "the fixture has no empty brick to leave out\n" << err;
  EXPECT_EQ(plans.back().first, plans.back().second) << "minip was drawn from the transparent rule's bricks\n" << err;
  const CommandResult r = run_sparsecast("render --scene " + (dir_ / "minip_scene.json").string() +
                                             " --ess none --residency dense -o " + (dir_ / "none.png").string(), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned w1 = 0, h1 = 0, w2 = 0, h2 = 0;
  const auto viewed = read_png_rgba8((dir_ / "minip.png").string(), w1, h1);
  const auto none = read_png_rgba8((dir_ / "none.png").string(), w2, h2);
  EXPECT_EQ(w1, w2);
  EXPECT_TRUE(viewed == none) << "the minip frame of the streamed volume differs from every voxel read";
}

// Issue 33 item 4: keyframes added from the view (camera, table and clip changed between them),
// the timeline saved, the movie written from the viewer; `sparsecast movie --timeline` of the saved
// file (over the scene the viewer saved, overlays on) draws the same frames bit for bit, and
// `render --scene` of a frame's scene the same frame.
TEST_F(ViewCli, TheTimelineSavedByTheViewerPlaysBackToTheSameFrames) {
  XServer x(0);
  ASSERT_TRUE(x.up()) << "Xvfb did not start";
  fs::create_directories(dir_ / "vm");
  fs::create_directories(dir_ / "cm");
  const pid_t viewer = start(x, R"([
    {"type": "wait_refined", "timeout": 90}, {"type": "overlays", "show": "axes,scale-bar,colorbar"},
    {"type": "clip", "box": [[0, 96], [0, 80], [0, 64]]}, {"type": "wait_refined", "timeout": 90},
    {"type": "save_scene", "path": "base.json"}, {"type": "keyframe"},
    {"type": "drag", "from": [500, 240], "to": [580, 260], "duration": 0.5},
    {"type": "tf", "points": [[100, 0], [255, 1]], "colormap": "inferno"}, {"type": "wait_refined", "timeout": 90},
    {"type": "keyframe"},
    {"type": "wheel", "steps": 2}, {"type": "clip", "box": [[0, 96], [0, 80], [8, 40]]}, {"type": "wait_refined", "timeout": 90},
    {"type": "keyframe", "time": 2.5}, {"type": "save_timeline", "path": "saved.json"},
    {"type": "write_movie", "path": "vm/%05d.png", "frames": 5}, {"type": "play"},
    {"type": "wait_refined", "timeout": 90}, {"type": "screenshot", "path": "shot.png"},
    {"type": "save_scene", "path": "shot.json"}, {"type": "mark", "name": "done"}, {"type": "close"}])");
  ASSERT_GT(viewer, 0);
  const int status = wait_for(viewer, 180);
  const std::string err = slurp((dir_ / "err.txt").string()), out = slurp((dir_ / "out.txt").string());
  ASSERT_EQ(status, 0) << err;
  EXPECT_EQ(err.find("sparsecast: warning"), std::string::npos) << err;  // no keyframe event refused
  EXPECT_NE(out.find("played 2.500 s"), std::string::npos) << out;
  EXPECT_NE(out.find("mark done"), std::string::npos) << out;
  const nlohmann::json tl = nlohmann::json::parse(slurp((dir_ / "saved.json").string()));
  ASSERT_EQ(tl["keyframes"].size(), 3u);
  EXPECT_EQ(tl["keyframes"][2]["time"], 2.5);
  EXPECT_NE(tl["keyframes"][0]["transfer_function"], tl["keyframes"][1]["transfer_function"]);  // a table change
  EXPECT_NE(tl["keyframes"][1]["clip"], tl["keyframes"][2]["clip"]);                            // a clip change
  const std::string movie = "movie --scene " + (dir_ / "base.json").string() + " --timeline " +
                            (dir_ / "saved.json").string() + " --frames 5";
  const CommandResult m = run_sparsecast(movie + " -o " + (dir_ / "cm/%05d.png").string(), dir_);
  ASSERT_EQ(m.exit_code, 0) << m.err;
  for (int k = 0; k < 5; ++k) {
    char name[16];
    std::snprintf(name, sizeof name, "%05d.png", k);
    ASSERT_TRUE(fs::exists(dir_ / "vm" / name)) << name;
    EXPECT_TRUE(slurp((dir_ / "vm" / name).string()) == slurp((dir_ / "cm" / name).string())) << "frame " << k;
  }
  EXPECT_FALSE(slurp((dir_ / "vm/00000.png").string()) == slurp((dir_ / "vm/00004.png").string()));
  const CommandResult s = run_sparsecast(movie + " --scene-of-frame 2 -o " + (dir_ / "f2.json").string(), dir_);
  ASSERT_EQ(s.exit_code, 0) << s.err;
  const CommandResult r = run_sparsecast("render --scene " + (dir_ / "f2.json").string() + " -o " + (dir_ / "f2.png").string(), dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(slurp((dir_ / "f2.png").string()) == slurp((dir_ / "vm/00002.png").string())) << "render --scene of frame 2";
  // After the playback, the view it started from (the last keyframe's), overlays in the
  // screenshot as render draws them from the saved scene.
  const CommandResult again = run_sparsecast("render --scene " + (dir_ / "shot.json").string() + " -o " + (dir_ / "again.png").string(), dir_);
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_TRUE(slurp((dir_ / "again.png").string()) == slurp((dir_ / "shot.png").string())) << "the screenshot with overlays";
  EXPECT_TRUE(slurp((dir_ / "shot.png").string()) == slurp((dir_ / "vm/00004.png").string())) << "back at the last keyframe's view";
}
