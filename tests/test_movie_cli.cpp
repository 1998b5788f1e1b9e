// `sparsecast movie` (issue 33): a turntable and a keyframe timeline encoded (H.264 in MP4, VP9 in
// WebM) or written as PNGs; each frame is `render --scene` of its own scene (--scene-of-frame):
// the PNGs bit for bit, the decoded video at PSNR >= 40 dB; bad input is one line and no output.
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
using sparsecast::test_support::run_shell;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;
namespace fs = std::filesystem;

bool have_tool(const char* tool) { return std::system((std::string("command -v ") + tool + " >/dev/null 2>&1").c_str()) == 0; }

// ffprobe's frame count and size of the video stream: "N,W,H" (counted by decoding).
std::string probe(const std::string& video, const fs::path& dir) {
  const CommandResult r = run_shell("ffprobe -v error -count_frames -select_streams v:0 -show_entries "
                                    "stream=nb_read_frames,width,height -of csv=p=0:nk=1 " + video, dir);
  std::string s = r.out;
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

// PSNR over RGB of two 8-bit PNGs of one size.
double psnr(const std::string& a, const std::string& b) {
  unsigned wa = 0, ha = 0, wb = 0, hb = 0;
  const auto pa = sparsecast::read_png_rgba8(a, wa, ha), pb = sparsecast::read_png_rgba8(b, wb, hb);
  EXPECT_EQ(wa, wb);
  EXPECT_EQ(ha, hb);
  if (wa != wb || ha != hb) return 0;
  double sum = 0;
  size_t n = 0;
  for (size_t i = 0; i < pa.size(); ++i) {
    if (i % 4 == 3) continue;
    const double d = double(pa[i]) - double(pb[i]);
    sum += d * d;
    ++n;
  }
  return sum == 0 ? INFINITY : 10 * std::log10(255.0 * 255.0 / (sum / double(n)));
}

class MovieCli : public ::testing::Test {
 protected:
  void SetUp() override {
    vol_ = dir_.file("b_40x36x32_uint8.raw");
    ASSERT_EQ(run("synth --shape blobs --dims 40x36x32 --type uint8 --occupancy 0.2 -o " + vol_).exit_code, 0);
    look_ = vol_ + " --size 96x64 --tf ramp:40:255";
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  // `render --scene` of frame k's scene, to `png`.
  void render_frame(const std::string& movie_args, int k, const std::string& png) {
    const std::string scene = dir_.file("scene" + std::to_string(k) + ".json");
    const CommandResult s = run("movie " + movie_args + " --scene-of-frame " + std::to_string(k) + " -o " + scene);
    ASSERT_EQ(s.exit_code, 0) << s.err;
    const CommandResult r = run("render --scene " + scene + " -o " + png);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  // Frame k of a video decoded to a PNG by ffmpeg.
  std::string decode(const std::string& video, int k) {
    const std::string png = dir_.file("decoded" + std::to_string(k) + ".png");
    const CommandResult r = run_shell("ffmpeg -v error -y -i " + video + " -vf 'select=eq(n\\," + std::to_string(k) +
                                      ")' -frames:v 1 " + png, dir_.path());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return png;
  }
  sparsecast::test_support::TempDir dir_;
  std::string vol_, look_;
};

TEST_F(MovieCli, TurntableEncodesEveryFrameAsRenderDrawsIt) {
  const std::string args = look_ + " --turntable 360 --frames 8";
  fs::create_directory(dir_.path() / "png");
  const CommandResult p = run("movie " + args + " -o " + dir_.file("png/%05d.png"));
  ASSERT_EQ(p.exit_code, 0) << p.err;
  for (int k = 0; k < 8; ++k) ASSERT_TRUE(fs::exists(dir_.file("png/" + std::string(5 - 1, '0') + std::to_string(k) + ".png")));
  EXPECT_FALSE(fs::exists(dir_.file("png/00008.png")));
  // The frames turn: the first and the quarter turn differ.
  EXPECT_TRUE(slurp(dir_.file("png/00000.png")) != slurp(dir_.file("png/00002.png")));
  // Each frame is `render` of its scene, bit for bit.
  for (int k : {2, 7}) {
    const std::string png = dir_.file("render" + std::to_string(k) + ".png");
    render_frame(args, k, png);
    char name[32];
    std::snprintf(name, sizeof name, "png/%05d.png", k);
    EXPECT_TRUE(slurp(png) == slurp(dir_.file(name))) << "frame " << k;
  }
  if (!have_tool("ffprobe") || !have_tool("ffmpeg")) GTEST_SKIP() << "ffmpeg/ffprobe not installed (the ffmpeg package)";
  const std::string mp4 = dir_.file("turn.mp4");
  const CommandResult v = run("movie " + args + " -o " + mp4);
  if (v.exit_code != 0 && v.err.find("needs FFmpeg") != std::string::npos) GTEST_SKIP() << "built without FFmpeg";
  ASSERT_EQ(v.exit_code, 0) << v.err;
  EXPECT_EQ(probe(mp4, dir_.path()), "96,64,8");
  for (int k : {2, 7}) {
    const double db = psnr(decode(mp4, k), dir_.file("render" + std::to_string(k) + ".png"));
    EXPECT_GE(db, 40.0) << "frame " << k;
  }
}

TEST_F(MovieCli, TimelineWithATableAndAClipChangeRendersAndEncodes) {
  // Three keyframes 0.25 s apart at 12 frames/s: 7 frames. The camera orbits, the table's ramp
  // moves, the clip box closes to half the volume.
  const std::string timeline = dir_.file("timeline.json");
  std::ofstream(timeline) << R"({"keyframes": [
    {"time": 0, "camera": {"eye": [120, 60, 50], "at": [20, 18, 16], "up": [0, 0, 1]},
     "transfer_function": {"points": [[40, 1, 1, 1, 0], [255, 1, 1, 1, 1]]},
     "clip": {"box": [[0, 40], [0, 36], [0, 32]]}},
    {"time": 0.25, "camera": {"eye": [20, 120, 50], "at": [20, 18, 16], "up": [0, 0, 1]}},
    {"time": 0.5, "transfer_function": {"points": [[120, 1, 0.5, 0, 0], [255, 1, 0.5, 0, 1]]},
     "clip": {"box": [[0, 20], [0, 36], [0, 32]]}}]})";
  const std::string args = look_ + " --timeline " + timeline + " --fps 12";
  const CommandResult p = run("movie " + args + " -o " + dir_.file("t%d.png"));
  ASSERT_EQ(p.exit_code, 0) << p.err;
  EXPECT_TRUE(fs::exists(dir_.file("t6.png")));
  EXPECT_FALSE(fs::exists(dir_.file("t7.png")));
  EXPECT_TRUE(slurp(dir_.file("t0.png")) != slurp(dir_.file("t6.png")));
  // Frame 3 is half way through the table change and the clip change: the scene says so and
  // renders to the frame's bytes.
  const std::string png = dir_.file("r3.png");
  render_frame(args, 3, png);
  EXPECT_TRUE(slurp(png) == slurp(dir_.file("t3.png")));
  const auto scene = nlohmann::json::parse(slurp(dir_.file("scene3.json")));
  EXPECT_DOUBLE_EQ(scene["clip"]["box"][0][1].get<double>(), 30.0);                       // 40 -> 20, half way
  EXPECT_DOUBLE_EQ(scene["transfer_function"]["points"][0][0].get<double>(), 80.0);      // 40 -> 120, half way
  EXPECT_DOUBLE_EQ(scene["camera"]["at"][0].get<double>(), 20.0);
  if (!have_tool("ffprobe")) GTEST_SKIP() << "ffprobe not installed (the ffmpeg package)";
  const std::string webm = dir_.file("t.webm");
  // The orange table's sharp edges at 96x64: 4:2:0 chroma alone costs it 35.8 dB even lossless,
  // so this colourful movie is encoded 4:4:4 (the grey turntable above is 4:2:0).
  const CommandResult v = run("movie " + args + " --chroma 444 -o " + webm);
  if (v.exit_code != 0 && v.err.find("needs FFmpeg") != std::string::npos) GTEST_SKIP() << "built without FFmpeg";
  ASSERT_EQ(v.exit_code, 0) << v.err;
  EXPECT_EQ(probe(webm, dir_.path()), "96,64,7");
  EXPECT_GE(psnr(decode(webm, 3), png), 40.0) << "VP9 frame 3";
}

TEST_F(MovieCli, ChannelWindowsMoveAndEachFrameIsItsScene) {
  // Two channels in one brick file (drawn together, MIP); channel 1's window narrows over 4 frames.
  const std::string shells = dir_.file("s_40x36x32_uint8.raw"), scv = dir_.file("two.scv");
  ASSERT_EQ(run("synth --shape shells --dims 40x36x32 --type uint8 -o " + shells).exit_code, 0);
  ASSERT_EQ(run("convert " + vol_ + " " + shells + " -o " + scv).exit_code, 0);
  const std::string timeline = dir_.file("windows.json");
  std::ofstream(timeline) << R"({"keyframes": [{"time": 0, "channels": [{"index": 1, "window": [0, 255]}]},
                                               {"time": 1, "channels": [{"index": 1, "window": [150, 200]}]}]})";
  const std::string args = scv + " --size 64x64 --timeline " + timeline + " --frames 4";
  const CommandResult p = run("movie " + args + " -o " + dir_.file("w%d.png"));
  ASSERT_EQ(p.exit_code, 0) << p.err;
  EXPECT_TRUE(slurp(dir_.file("w0.png")) != slurp(dir_.file("w3.png")));
  const std::string png = dir_.file("wr2.png");
  render_frame(args, 2, png);
  EXPECT_TRUE(slurp(png) == slurp(dir_.file("w2.png")));
  // A window for a channel that is not drawn, and a table for a volume of several channels.
  std::ofstream(dir_.file("w5.json")) << R"({"keyframes": [{"time": 0, "channels": [{"index": 5, "window": [0, 1]}]}]})";
  std::ofstream(dir_.file("tf.json")) << R"({"keyframes": [{"time": 0, "transfer_function": {"points": [[0, 1, 1, 1, 1]]}}]})";
  for (const char* bad : {"w5.json", "tf.json"}) {
    const CommandResult r = run("movie " + scv + " --size 64x64 --timeline " + dir_.file(bad) + " -o " + dir_.file("x%d.png"));
    EXPECT_EQ(r.exit_code, 1) << bad << ": " << r.err;
  }
}

TEST_F(MovieCli, AStreamedBrickFileOverBudgetDrawsEachFrameAsRenderDoes) {
  // The king snake under a 4 MiB budget (its occupied bricks do not fit: a coarser level stands
  // in, the nearest fine bricks in view fill the rest). Each frame is re-planned for its camera
  // and drawn once its bricks are resident: the PNG `render --scene` of that frame draws.
  const std::string raw =
      std::string(SPARSECAST_SHARED_DATA) + "/osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw";
  if (!fs::exists(raw)) GTEST_SKIP() << "shared volume missing: " << raw;
  const std::string scv = dir_.file("k.scv");
  ASSERT_EQ(run("convert " + raw + " -o " + scv).exit_code, 0);
  const std::string args = scv + " --tf ramp:106:255 --budget 4M --residency sparse --size 64x64 --turntable 360 --frames 4";
  const CommandResult p = run("movie " + args + " -o " + dir_.file("k%d.png"));
  ASSERT_EQ(p.exit_code, 0) << p.err;
  for (int k : {1, 3}) {
    const std::string png = dir_.file("kr" + std::to_string(k) + ".png");
    render_frame(args, k, png);
    EXPECT_TRUE(slurp(png) == slurp(dir_.file("k" + std::to_string(k) + ".png"))) << "frame " << k;
  }
  EXPECT_TRUE(slurp(dir_.file("k0.png")) != slurp(dir_.file("k1.png")));
}

TEST_F(MovieCli, BadInputIsOneLineAndLeavesNothing) {
  std::ofstream(dir_.file("bad.json")) << R"({"keyframes": [{"time": 0}, )";
  std::ofstream(dir_.file("back.json")) << R"({"keyframes": [{"time": 1}, {"time": 0.5}]})";
  std::ofstream(dir_.file("key.json")) << R"({"keyframes": [{"time": 0, "camra": {}}]})";
  std::ofstream(dir_.file("none.json")) << R"({"keyframes": []})";
  const std::string mp4 = dir_.file("out.mp4");
  const std::vector<std::string> bad = {
      look_ + " -o " + mp4,                                   // neither --turntable nor --timeline
      look_ + " --turntable 360 -o " + mp4,                   // no --frames
      look_ + " --turntable 360 --frames 0 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --fps 0 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --fps 100000 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --crf 99 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --crf -5 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --chroma 422 -o " + mp4,
      look_ + " --turntable nan --frames 4 -o " + mp4,
      vol_ + " --size 95x64 --turntable 360 --frames 4 -o " + mp4,  // odd width for 4:2:0
      look_ + " --turntable 360 --frames 4 -o " + dir_.file("no/such/folder/out.mp4"),
      look_ + " --turntable 360 --frames 4 -o " + dir_.file("no/such/%03d.png"),
      look_ + " --turntable 360 --frames 4 -o " + dir_.file("out.avi"),
      look_ + " --turntable 360 --frames 4 -o " + dir_.file("f%s.png"),
      look_ + " --turntable 360 --frames 4 -o " + dir_.file("f%d%d.png"),
      look_ + " --timeline " + dir_.file("bad.json") + " -o " + mp4,
      look_ + " --timeline " + dir_.file("back.json") + " -o " + mp4,
      look_ + " --timeline " + dir_.file("key.json") + " -o " + mp4,
      look_ + " --timeline " + dir_.file("none.json") + " -o " + mp4,
      look_ + " --timeline " + dir_.file("missing.json") + " -o " + mp4,
      look_ + " --turntable 90 --timeline " + dir_.file("back.json") + " --frames 3 -o " + mp4,
      look_ + " --turntable 360 --frames 4 --scene-of-frame 4 -o " + dir_.file("s.json"),
  };
  for (const std::string& args : bad) {
    const CommandResult r = run("movie " + args);
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << ": exit " << r.exit_code;
    EXPECT_NE(r.err.find("error"), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
  }
  for (const auto& e : fs::recursive_directory_iterator(dir_.path())) {
    const std::string name = e.path().filename().string();
    EXPECT_TRUE(name.find("out") == std::string::npos && name.find(".tmp") == std::string::npos &&
                name.find(".png") == std::string::npos && name != "s.json")
        << "left behind: " << e.path();
  }
}

TEST_F(MovieCli, AnInterruptedMovieLeavesNoFile) {
  if (!have_tool("timeout")) GTEST_SKIP() << "no timeout(1)";
  const std::string mp4 = dir_.file("long.mp4");
  // 2,000 frames take far longer than the 1 s before SIGINT.
  const CommandResult r = run_shell("timeout -s INT 1 " + std::string(SPARSECAST_EXE) + " movie " + look_ +
                                        " --turntable 360 --frames 2000 -o " + mp4, dir_.path());
  EXPECT_NE(r.exit_code, 0) << r.err;
  for (const auto& e : fs::directory_iterator(dir_.path()))
    EXPECT_EQ(e.path().filename().string().find("long"), std::string::npos) << "left behind: " << e.path();
}

}  // namespace
