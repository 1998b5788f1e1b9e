#pragma once
// The fixture of the viewer's end-to-end tests (test_view_cli.cpp, test_view_window_cli.cpp): an
// Xvfb of the test's own, the viewer started on it with a replay file, and window grabs read back
// through the X server (`import -window root`).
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

namespace sparsecast::test_support::view_cli {

namespace fs = std::filesystem;

inline bool have(const char* program) { return std::system((std::string("command -v ") + program + " >/dev/null 2>&1").c_str()) == 0; }

inline pid_t spawn_shell(const std::string& command) {
  pid_t pid = 0;
  const char* argv[] = {"/bin/sh", "-c", command.c_str(), nullptr};
  if (posix_spawn(&pid, "/bin/sh", nullptr, nullptr, const_cast<char**>(argv), environ) != 0) return -1;
  return pid;
}

// Exit status of `pid` within `seconds` (-1: ended by a signal; -2: still running, then killed).
inline int wait_for(pid_t pid, double seconds) {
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

inline bool wait_for_text(const fs::path& file, const std::string& text, double seconds) {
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
inline unsigned panel_width(unsigned w) { return std::min(320u, w / 2); }

// Pixels of the window's volume area (right of the panel, inside the 640x480 window at 0,0) that
// are not black, and how many differ between two grabs.
inline size_t lit(const std::vector<uint8_t>& p, unsigned w) {
  size_t n = 0;
  for (unsigned y = 0; y < 480; ++y)
    for (unsigned x = 360; x < 640; ++x) n += p[(size_t(y) * w + x) * 4] + p[(size_t(y) * w + x) * 4 + 1] > 20;
  return n;
}
inline size_t differing(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b, unsigned w) {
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

// Pixels of `frame` (fw x fh RGBA) that differ from the window grab `g` (gw wide) placed at x0.
inline size_t not_shown(const std::vector<uint8_t>& frame, unsigned fw, unsigned fh, const std::vector<uint8_t>& g,
                        unsigned gw, unsigned x0) {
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

}  // namespace sparsecast::test_support::view_cli
