// End-to-end tests of `sparsecast view` under Xvfb, driven by --replay as a person would drive it
// with the mouse, with the window's pixels read back through the X server (`import -window root`).
// The window's own behaviour (the docked panel, enlarged moving frames, a lost display, bad
// replays) is tested in test_view_window_cli.cpp.
#include <gtest/gtest.h>

#include "view_cli_fixture.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;
using namespace sparsecast::test_support::view_cli;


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
