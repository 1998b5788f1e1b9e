// End-to-end tests of the `sparsecast` command: scene files, the sweep (issue 6), the filter and
// block-size defaults, coarser levels, 2D transfer functions and large TIFF inputs (the rest:
// test_cli.cpp).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <tiffio.h>
#include <zlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <map>
#include <set>
#include <sstream>

#include "core/image.hpp"
#include "io/scv_reader.hpp"
#include "scv_patch.hpp"
#include "python_fixture.hpp"
#include "cli_fixture.hpp"

using namespace sparsecast::test_support;
using namespace sparsecast::test_support::cli;

TEST_F(Cli, SceneFileRendersAndTheCommandLineOverridesIt) {
  synth("shells_32x32x32_uint8.raw", "--shape shells --dims 32x32x32");
  {
    std::ofstream(dir_.file("tf.json")) << R"({"points": [[60, 1, 0.8, 0.5, 0], [255, 1, 1, 1, 0.9]]})";
    std::ofstream(dir_.file("scene.json")) << R"({
      "volume": {"path": "shells_32x32x32_uint8.raw"},
      "transfer_function": {"points": [[60, 1, 0.8, 0.5, 0], [255, 1, 1, 1, 0.9]]},
      "camera": {"view": "+z"},
      "image": {"width": 40, "height": 30},
      "quality": {"sampling": 1.5, "ess": "chebyshev"},
      "effects": {"shading": true, "jitter": {"seed": 3}}
    })";
  }
  // The scene from another working directory: its paths are relative to the scene file.
  CommandResult r = run("render --scene " + dir_.file("scene.json") + " -o " + dir_.file("a.png") + " --stats " +
                        dir_.file("a.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned w = 0, h = 0;
  sparsecast::read_png_rgba8(dir_.file("a.png"), w, h);
  EXPECT_EQ(w, 40u);
  EXPECT_EQ(h, 30u);
  const auto stats = nlohmann::json::parse(slurp(dir_.file("a.json")));
  EXPECT_TRUE(stats["effects"]["shading"].is_object());
  EXPECT_EQ(stats["effects"]["jitter"]["seed"], 3);
  EXPECT_EQ(stats["sampling"], 1.5);
  // The same scene spelled on the command line renders the same bytes.
  r = run("render " + dir_.file("shells_32x32x32_uint8.raw") + " --view +z --size 40x30 --sampling 1.5 --tf " +
          dir_.file("tf.json") + " --shading on --jitter 3 -o " + dir_.file("b.png"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("a.png")), slurp(dir_.file("b.png")));
  // Options given on the command line win over the scene.
  r = run("render --scene " + dir_.file("scene.json") + " --size 24x20 --shading off --jitter off -o " +
          dir_.file("c.png") + " --stats " + dir_.file("c.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  sparsecast::read_png_rgba8(dir_.file("c.png"), w, h);
  EXPECT_EQ(w, 24u);
  const auto c = nlohmann::json::parse(slurp(dir_.file("c.json")));
  EXPECT_EQ(c["effects"]["shading"], false);
  EXPECT_EQ(c["effects"]["jitter"], false);
}

TEST_F(Cli, BadSceneFilesFailWithOneLine) {
  synth("v_16x16x16_uint8.raw", "--shape shells --dims 16x16x16");
  const std::string vol = R"("volume": {"path": "v_16x16x16_uint8.raw"})";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"typo", "{" + vol + R"(, "effects": {"shadng": true}})"},
      {"type", "{" + vol + R"(, "image": {"width": "big", "height": 4}})"},
      {"json", "{" + vol + ", "},
      {"novolume", R"({"image": {"width": 8, "height": 8}})"},
      {"unsorted", "{" + vol + R"(, "effects": {"gradient_opacity": {"points": [[5, 1], [1, 0]]}}})"},
      {"lights", "{" + vol + R"(, "effects": {"shading": {"lights": [{}, {}, {}, {}, {}]}}})"},
      {"shininess", "{" + vol + R"(, "effects": {"shading": {"shininess": 0}}})"},
      {"camera", "{" + vol + R"(, "camera": {"eye": [1, 2]}})"},
  };
  for (const auto& [name, text] : cases) {
    std::ofstream(dir_.file(name + ".json")) << text;
    expect_clean_failure("render --scene " + dir_.file(name + ".json") + " -o " + dir_.file(name + ".png"));
    EXPECT_FALSE(std::filesystem::exists(dir_.file(name + ".png"))) << name;
  }
  expect_clean_failure("render --scene " + dir_.file("missing.json"));
  expect_clean_failure("render " + dir_.file("v_16x16x16_uint8.raw") + " --gradient-opacity 1:2");
  expect_clean_failure("render " + dir_.file("v_16x16x16_uint8.raw") + " --jitter sometimes");
  std::ofstream(dir_.file("ok.json")) << "{" + vol + "}";
  expect_clean_failure("sweep " + dir_.file("ok.json") + " -o " + dir_.file("ok"));  // would overwrite the scene
}

// --filter: the default (auto) is the linear filter on lavapipe, reported in the output line, the
// stats and a saved scene; exact and linear are different images, each the same with every
// skipping mode; a scene file's quality.filter is read back.
TEST_F(Cli, FilterDefaultsToLinearAndEachModeIsExactAcrossSkipping) {
  const std::string vol = synth("f_60x50x40_uint8.raw", "--shape blobs --dims 60x50x40 --type uint8");
  const std::string view = " --size 48x40 --tf ramp:40:255 ";
  std::map<std::string, std::string> images;
  for (const std::string filter : {"", "exact", "linear"}) {
    for (const std::string ess : {"none", "block", "chebyshev"}) {
      const std::string png = dir_.file("f_" + filter + "_" + ess + ".png"), stats = dir_.file("f.json");
      const CommandResult r = run("render " + vol + view + "--ess " + ess + (filter.empty() ? "" : " --filter " + filter) +
                                  " -o " + png + " --stats " + stats);
      ASSERT_EQ(r.exit_code, 0) << r.err;
      const std::string used = nlohmann::json::parse(slurp(stats))["filter"];
      EXPECT_EQ(used, filter.empty() ? "linear" : filter) << "lavapipe filters uint8 images linearly";
      EXPECT_NE(r.out.find("filter " + used), std::string::npos) << r.out;
      images[filter + "/" + ess] = slurp(png);
    }
    EXPECT_EQ(images[filter + "/block"], images[filter + "/none"]) << filter;
    EXPECT_EQ(images[filter + "/chebyshev"], images[filter + "/none"]) << filter;
  }
  EXPECT_EQ(images["/none"], images["linear/none"]);
  // The two filters may give the same bits: on lavapipe the linear filter runs the sampler's float
  // path (render/ray_cast_pass.cpp), whose trilinear weights are the exact mode's on this volume
  // (at d667d7e its 8-bit fixed-point path made them differ). The variant that ran is the one
  // --stats names above (VolumeRenderer::last_variant, the pipeline's key).
  const std::string scene = dir_.file("f.scene.json");
  std::ofstream(scene) << ("{\"volume\": {\"path\": \"" + vol + "\"}, \"transfer_function\": \"ramp:40:255\", "
                    "\"image\": {\"width\": 48, \"height\": 40}, \"quality\": {\"ess\": \"none\", \"filter\": \"exact\"}}");
  ASSERT_EQ(run("render --scene " + scene + " -o " + dir_.file("s.png")).exit_code, 0);
  EXPECT_EQ(slurp(dir_.file("s.png")), images["exact/none"]);
}

TEST_F(Cli, CellsDefaultOnAtBlock4OnLavapipeWithTheSameImage) {
  const std::string vol = synth("c_60x50x40_uint8.raw", "--shape shells --dims 60x50x40 --type uint8");
  const std::string view = " --size 48x40 --tf ramp:120:255 ";
  std::map<std::string, std::string> images;
  std::map<std::string, uint64_t> samples;
  // Without --block lavapipe takes B = 1 (no cell masks: auto has nothing to use), --cells on
  // takes B = 4; with --block 4 auto is on (a CPU device).
  const std::map<std::string, std::pair<unsigned, bool>> want = {
      {"", {1, false}}, {"--cells on", {4, true}}, {"--block 4", {4, true}}, {"--block 4 --cells off", {4, false}}};
  for (const auto& [options, expected] : want) {
    const std::string png = dir_.file("c_" + std::to_string(images.size()) + ".png"), stats = dir_.file("c.json");
    const CommandResult r = run("render " + vol + view + options + " -o " + png + " --stats " + stats);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto j = nlohmann::json::parse(slurp(stats));
    EXPECT_EQ(j["block"].get<unsigned>(), expected.first) << options;
    EXPECT_EQ(j["cell_skipping"].get<bool>(), expected.second) << options;
    EXPECT_EQ(j["cell_map_ms"].is_null(), !expected.second) << options;
    EXPECT_EQ(r.out.find("+ cells") != std::string::npos, expected.second) << r.out;
    images[options] = slurp(png);
    samples[options] = j["samples_per_frame"].get<uint64_t>();
  }
  for (const auto& [options, image] : images) EXPECT_EQ(image, images[""]) << options;
  EXPECT_LT(samples["--block 4"], samples["--block 4 --cells off"]);
  // Float volumes have no cell map: auto leaves it off, on is refused; a bad value too.
  const std::string f = synth("c_20x20x20_float32.raw", "--shape shells --dims 20x20x20 --type float32");
  const CommandResult fa = run("render " + f + " --size 16x16 -o " + dir_.file("f.png") + " --stats " + dir_.file("f.json"));
  ASSERT_EQ(fa.exit_code, 0) << fa.err;
  EXPECT_FALSE(nlohmann::json::parse(slurp(dir_.file("f.json")))["cell_skipping"].get<bool>());
  const CommandResult fo = run("render " + f + " --size 16x16 --cells on -o " + dir_.file("f2.png"));
  EXPECT_NE(fo.exit_code, 0);
  EXPECT_NE(fo.err.find("--cells on needs a dense volume of an integer type"), std::string::npos) << fo.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("f2.png")));
  const CommandResult bad = run("render " + vol + " --cells maybe -o " + dir_.file("b.png"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("--cells must be auto, on or off"), std::string::npos) << bad.err;
}

// Without --block a volume in memory takes the finest map that stays small on a CPU device
// (auto_dense_block_size): B = 1 with skipping, 4 without; and --ess auto takes anisotropic
// there; every one gives the same image. A streamed brick file
// cannot take blocks finer than its 4^3 summaries: a one-line error, nothing written.
TEST_F(Cli, BlockSizeAutoIsFineOnLavapipeAndStreamedBrickFilesRefuseFinerBlocks) {
  const std::string vol = synth("a_40x36x30_uint8.raw", "--shape blobs --dims 40x36x30 --type uint8");
  const std::map<std::string, std::pair<unsigned, std::string>> want = {
      {"", {1, "anisotropic"}},        {"--ess block", {1, "block"}},      {"--ess chebyshev", {1, "chebyshev"}},
      {"--ess none", {4, "none"}},     {"--block 2", {2, "anisotropic"}}, {"--block 16", {16, "anisotropic"}}};
  std::string first;
  for (const auto& [options, expected] : want) {
    const std::string png = dir_.file("a.png"), stats = dir_.file("a.json");
    const CommandResult r = run("render " + vol + " --size 40x40 --tf ramp:100:255 " + options + " -o " + png +
                                " --stats " + stats);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto j = nlohmann::json::parse(slurp(stats));
    EXPECT_EQ(j["block"].get<unsigned>(), expected.first) << options;
    EXPECT_EQ(j["ess"].get<std::string>(), expected.second) << options;
    if (first.empty()) first = slurp(png);
    EXPECT_EQ(slurp(png), first) << options;
  }
  const std::string scv = dir_.file("a.scv");
  ASSERT_EQ(run("convert " + vol + " -o " + scv).exit_code, 0);
  const CommandResult fine = run("render " + scv + " --block 2 --size 40x40 -o " + dir_.file("s.png"));
  EXPECT_NE(fine.exit_code, 0);
  EXPECT_NE(fine.err.find("--block 2 is finer than the brick file's 4^3 block summaries"), std::string::npos) << fine.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("s.png")));
  const CommandResult dense = run("render " + scv + " --block 2 --residency dense --size 40x40 --tf ramp:100:255 -o " +
                                  dir_.file("d.png"));
  ASSERT_EQ(dense.exit_code, 0) << dense.err;
  EXPECT_EQ(slurp(dir_.file("d.png")), first);
  const CommandResult bad = run("render " + vol + " --block 3 -o " + dir_.file("b.png"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("block size must be 1, 2, 4, 8 or 16"), std::string::npos) << bad.err;
  // The 8 octant maps stacked along z: 8 x 600 planes exceed lavapipe's 4096 (auto takes B = 2).
  const std::string deep = synth("a_8x8x600_uint8.raw", "--shape blobs --dims 8x8x600 --type uint8");
  const CommandResult aniso = run("render " + deep + " --ess anisotropic --block 1 --size 16x16 -o " + dir_.file("x.png"));
  EXPECT_NE(aniso.exit_code, 0);
  EXPECT_NE(aniso.err.find("stacks its 8 octant maps along z"), std::string::npos) << aniso.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("x.png")));
  const CommandResult fits = run("render " + deep + " --ess anisotropic --size 16x16 -o " + dir_.file("x.png") +
                                 " --stats " + dir_.file("x.json"));
  ASSERT_EQ(fits.exit_code, 0) << fits.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(dir_.file("x.json")))["block"].get<unsigned>(), 2u);
}

TEST_F(Cli, SweepWritesTableJsonAndPlotAndErrorFallsWithSampling) {
  synth("s_24x24x24_float32.raw", "--shape shells --dims 24x24x24 --type float32");
  std::ofstream(dir_.file("scene.json")) << R"({"volume": {"path": "s_24x24x24_float32.raw"},
      "image": {"width": 24, "height": 24}, "effects": {"shading": true}})";
  const std::string prefix = dir_.file("report");
  const CommandResult r = run("sweep " + dir_.file("scene.json") + " -o " + prefix +
                              " --frames 1 --rounds 1 --samplings 0.5,2,8 --levels 2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(slurp(prefix + ".json"));
  std::map<std::string, double> rmse;
  std::map<std::string, double> opacity;  // --opacity-correction exact / table, against the oracle
  std::set<std::string> parameters;
  double block_rmse = -1;
  for (const auto& row : report["rows"]) {
    parameters.insert(row["parameter"].get<std::string>());
    const double e = row["error"]["rmse"].get<double>();
    if (row["parameter"] == "sampling") rmse[row["value"].get<std::string>()] = e;
    if (row["parameter"] == "opacity") opacity[row["value"].get<std::string>()] = e;
    if (row["parameter"] == "block") {
      // Skipping is exact: the block size changes time, never the image.
      if (block_rmse >= 0) {
        EXPECT_EQ(e, block_rmse);
      }
      block_rmse = e;
    }
    EXPECT_GT(row["frame_ms_median"].get<double>(), 0.0);
  }
  EXPECT_EQ(parameters, (std::set<std::string>{"sampling", "block", "filter", "level", "precision", "opacity"}));
  // The quality mode's row: its error stays near the exact correction's (the table is corrected
  // for the view's nominal step; rays whose step differs by the rounding of Eqn 2 differ a little).
  ASSERT_EQ(opacity.size(), 2u);
  EXPECT_LT(std::abs(opacity["table"] - opacity["exact"]), 0.015);
  ASSERT_EQ(rmse.size(), 3u);
  EXPECT_LT(rmse["2"], rmse["0.5"]);
  EXPECT_LT(rmse["8"], 0.01 * rmse["0.5"]) << "f = 8 is the reference's own rate: only float rounding is left";
  EXPECT_EQ(report["effect_cost"].size(), 6u);  // none, four alone, all
  EXPECT_GT(report["free_check"]["ratio_of_medians"].get<double>(), 0.0);
  const std::string md = slurp(prefix + ".md");
  EXPECT_NE(md.find("## Sampling factor"), std::string::npos);
  EXPECT_NE(md.find("| 0.5 |"), std::string::npos);
  EXPECT_NE(md.find("## Effects not asked for are free"), std::string::npos);
  EXPECT_NE(slurp(prefix + ".svg").find("<polyline"), std::string::npos);
  // Existing outputs are kept unless --force.
  const CommandResult again = run("sweep " + dir_.file("scene.json") + " -o " + prefix + " --frames 1");
  EXPECT_EQ(again.exit_code, 1);
}

// When level 0 of a brick file does not fit the device's sparse images, a coarser level is
// rendered: the rays must be in that level's texel space, so the frame equals the dense render
// of the exported level with its spacing (it was drawn at twice the size before this test).
TEST_F(Cli, ACoarserLevelRenderedSparseEqualsItsDenseExport) {
  const std::string vol = synth("s_150x70x45_uint8.raw", "--shape shells --dims 150x70x45 --type uint8");
  const std::string scv = dir_.file("s.scv");
  ASSERT_EQ(run("convert " + vol + " -o " + scv).exit_code, 0);
  ASSERT_EQ(run("export " + scv + " --level 1 -o " + dir_.file("l1_75x35x23_uint8.raw")).exit_code, 0);
  const std::string view = " --size 48x40 --tf ramp:60:255 --range 0:255 --eye 300,-120,160 --at 75,35,22 --up 0,0,1 --filter exact ";
  // 300 KiB per image: a level-0 brick layer (9 pages, 576 KiB) cannot fit, level 1 (4 pages) can.
  CommandResult r = run("render " + scv + view + "--max-image-bytes 300K --shading on -o " + dir_.file("sparse.png") +
                        " --stats " + dir_.file("s.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(dir_.file("s.json")))["level"], 1) << r.err;
  r = run("render " + dir_.file("l1_75x35x23_uint8.raw") + view + "--spacing 2,2,2 --shading on -o " + dir_.file("dense.png"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("sparse.png")), slurp(dir_.file("dense.png")));
}

// A volume on the command line comes with its own dims and type, whatever the scene's volume
// section says; and a typo in a section that the command line overrides still fails.
TEST_F(Cli, SceneVolumeSectionIsTheScenesOwnAndOverriddenSectionsAreStillChecked) {
  const std::string vol = synth("v_16x16x16_uint8.raw", "--shape shells --dims 16x16x16");
  const std::string scv = dir_.file("v.scv");
  ASSERT_EQ(run("convert " + vol + " -o " + scv).exit_code, 0);
  std::ofstream(dir_.file("scene.json")) << R"({"volume": {"path": "elsewhere_8x8x8_uint16.raw", "dims": [8, 8, 8], "type": "uint16"},
      "image": {"width": 20, "height": 10}})";
  CommandResult r = run("render " + scv + " --scene " + dir_.file("scene.json") + " -o " + dir_.file("a.png"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  std::ofstream(dir_.file("typo.json")) << R"({"volume": {"path": "v_16x16x16_uint8.raw"}, "image": {"widht": 20, "height": 10}})";
  expect_clean_failure("render --scene " + dir_.file("typo.json") + " --size 8x8 -o " + dir_.file("b.png"));
}

TEST_F(Cli, TwoDimensionalTransferFunctionFromASceneOrAFile) {
  synth("v_24x24x24_uint8.raw", "--shape shells --dims 24x24x24");
  const std::string rows = R"({"rows": [{"gradient": 0, "points": [[60, 0, 0, 1, 0], [255, 0, 0.5, 1, 0.05]]},
                                         {"gradient": 30, "points": [[60, 1, 0.6, 0.2, 0.3], [255, 1, 1, 1, 0.9]]}]})";
  std::ofstream(dir_.file("tf2d.json")) << rows;
  std::ofstream(dir_.file("scene.json")) << R"({"volume": {"path": "v_24x24x24_uint8.raw"}, "image": {"width": 32, "height": 32},
      "effects": {"transfer_2d": )" + rows + "}}";
  CommandResult r = run("render --scene " + dir_.file("scene.json") + " -o " + dir_.file("a.png") + " --stats " + dir_.file("a.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto stats = nlohmann::json::parse(slurp(dir_.file("a.json")));
  EXPECT_EQ(stats["effects"]["transfer_2d"]["rows"].size(), 2u);
  r = run("render " + dir_.file("v_24x24x24_uint8.raw") + " --size 32x32 --tf2d " + dir_.file("tf2d.json") + " -o " + dir_.file("b.png"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("a.png")), slurp(dir_.file("b.png")));
  expect_clean_failure("render " + dir_.file("v_24x24x24_uint8.raw") + " --tf ramp:0:255 --tf2d " + dir_.file("tf2d.json"));
  std::ofstream(dir_.file("bad.json")) << R"({"rows": [{"gradient": 5, "points": [[0, 1, 1, 1, 1]]}, {"gradient": 5, "points": [[0, 1, 1, 1, 1]]}]})";
  expect_clean_failure("render " + dir_.file("v_24x24x24_uint8.raw") + " --tf2d " + dir_.file("bad.json"));
}

// A stack of 70,000 pages as python3-tifffile writes it (one classic TIFF, one IFD per page):
// every slice in place after convert and export (issue 15).
TEST_F(Cli, SeventyThousandTifffilePagesConvertInPlace) {
  using namespace sparsecast::test_support;
  if (const std::string why = python_missing({"numpy", "tifffile"}); !why.empty()) GTEST_SKIP() << why;
  const std::string tif = dir_.file("pages.tif"), raw = dir_.file("pages.raw");
  ASSERT_TRUE(run_python(R"(
import sys
import numpy as np, tifffile
z = np.arange(70000, dtype=np.uint32)[:, None, None]
y, x = np.mgrid[0:3, 0:5]
vol = ((z * 15 + y * 5 + x) % 65521).astype(np.uint16)  # every page different
tifffile.imwrite(sys.argv[1], vol, metadata=None, photometric='minisblack')
vol.tofile(sys.argv[2])
)", {tif, raw}));
  const CommandResult c = run("convert " + tif + " -o " + dir_.file("pages.scv"));
  ASSERT_EQ(c.exit_code, 0) << c.err;
  ASSERT_EQ(run("export " + dir_.file("pages.scv") + " -o " + dir_.file("back.raw")).exit_code, 0);
  EXPECT_EQ(slurp(dir_.file("back.raw")), slurp(raw));
  EXPECT_NE(c.out.find("5x3x70000 uint16"), std::string::npos) << c.out;
}

// An OME-TIFF as python3-tifffile writes it (ZCYX, physical sizes in µm): --channel picks the
// channel's pages (without it both are kept) and `info` shows the physical sizes as the spacing.
TEST_F(Cli, TifffileOmeTiffPhysicalSizesBecomeTheSpacing) {
  using namespace sparsecast::test_support;
  if (const std::string why = python_missing({"numpy", "tifffile"}); !why.empty()) GTEST_SKIP() << why;
  const std::string tif = dir_.file("cells.ome.tif"), raw = dir_.file("channel1.raw");
  ASSERT_TRUE(run_python(R"(
import sys
import numpy as np, tifffile
v = (np.arange(5 * 2 * 20 * 24, dtype=np.uint32).reshape(5, 2, 20, 24) * 7 % 65521).astype(np.uint16)
tifffile.imwrite(sys.argv[1], v, ome=True, photometric='minisblack',
                 metadata={'axes': 'ZCYX', 'PhysicalSizeX': 0.25, 'PhysicalSizeY': 0.5, 'PhysicalSizeZ': 2.0})
v[:, 1].tofile(sys.argv[2])
)", {tif, raw}));
  const std::string scv = dir_.file("cells.scv");
  // Two channels and no --channel: both kept.
  const std::string all = dir_.file("cells_all.scv");
  ASSERT_EQ(run("convert " + tif + " -o " + all).exit_code, 0);
  EXPECT_EQ(nlohmann::json::parse(run("info --json " + all).out)["channels"].size(), 2u);
  // The sweep measures one channel: a volume of two is refused in one line naming --channel.
  std::ofstream(dir_.file("two.json")) << R"({"volume": {"path": ")" + tif + R"("}, "image": {"width": 8, "height": 8}})";
  expect_clean_failure("sweep " + dir_.file("two.json") + " -o " + dir_.file("two_sweep"));
  EXPECT_NE(run("sweep " + dir_.file("two.json") + " -o " + dir_.file("two_sweep")).err.find("convert --channel"), std::string::npos);
  ASSERT_EQ(run("convert " + tif + " -o " + scv + " --channel 1").exit_code, 0);
  const auto info = nlohmann::json::parse(run("info --json " + scv).out);
  EXPECT_EQ(info["spacing"], nlohmann::json({0.25, 0.5, 2.0}));
  EXPECT_EQ(info["dims"], nlohmann::json({24, 20, 5}));
  ASSERT_EQ(run("export " + scv + " -o " + dir_.file("back.raw")).exit_code, 0);
  EXPECT_EQ(slurp(dir_.file("back.raw")), slurp(raw));
}

// Issue 27: a page far larger than the converter's waves (16384^2 uint8 zeros, 256 MiB, in 512^2
// zlib tiles) converts in memory well below its size. Peak RSS above that of a 1024^2 page of the
// same layout (the binary's own): 68 MiB on the 2-core VM, 0.27 of the page; before the next
// levels were fed in waves it was 140 MiB, 0.55. Held to 0.4. On at most two CPUs (taskset), as
// the waves and so the rows held grow with the thread count; about a second.
TEST_F(Cli, ConvertsALargeTiledPageInBoundedMemory) {
  if (std::system("taskset -c 0 true >/dev/null 2>&1") != 0) GTEST_SKIP() << "no taskset";
  auto write_zeros = [](const std::string& path, uint32_t n) {
    std::vector<uint8_t> tile(512 * 512, 0), packed(compressBound(uLong(tile.size())));
    uLongf packed_bytes = uLongf(packed.size());
    ASSERT_EQ(compress2(packed.data(), &packed_bytes, tile.data(), uLong(tile.size()), 6), Z_OK);
    TIFF* tif = TIFFOpen(path.c_str(), "w");
    ASSERT_NE(tif, nullptr);
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, n);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, n);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, uint16_t(8));
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(tif, TIFFTAG_COMPRESSION, COMPRESSION_ADOBE_DEFLATE);
    TIFFSetField(tif, TIFFTAG_TILEWIDTH, 512u);
    TIFFSetField(tif, TIFFTAG_TILELENGTH, 512u);
    for (uint32_t t = 0, tiles = TIFFNumberOfTiles(tif); t < tiles; ++t)  // the same zlib tile
      ASSERT_EQ(TIFFWriteRawTile(tif, t, packed.data(), tmsize_t(packed_bytes)), tmsize_t(packed_bytes));
    TIFFClose(tif);
  };
  auto peak_kib = [] {
    rusage u{};
    getrusage(RUSAGE_CHILDREN, &u);  // the largest child waited for yet
    return long(u.ru_maxrss);
  };
  const std::string small = dir_.file("small.tif"), large = dir_.file("large.tif");
  write_zeros(small, 1024);
  write_zeros(large, 16384);
  ASSERT_EQ(run_env("", "convert " + small + " -o " + dir_.file("small.scv")).exit_code, 0);
  const long base = peak_kib();
  const std::string command = std::string("taskset -c 0,1 ") + SPARSECAST_EXE + " convert " + large + " -o " +
                              dir_.file("large.scv") + " >/dev/null 2>" + dir_.file("stderr");
  ASSERT_EQ(std::system(command.c_str()), 0) << slurp(dir_.file("stderr"));
  const long peak = peak_kib(), page_kib = 16384L * 16384 / 1024;
  EXPECT_LT(peak - base, page_kib * 2 / 5) << "peak " << peak << " KiB, a 1024^2 page's " << base << " KiB";
  const auto info = nlohmann::json::parse(run("info --json " + dir_.file("large.scv")).out);
  EXPECT_EQ(info["dims"], nlohmann::json({16384, 16384, 1}));
}
