// End-to-end tests of the `sparsecast` command: what a user or a script sees (scene files, the
// sweep, filters, block sizes and TIFF inputs: test_scene_cli.cpp).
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

TEST_F(Cli, RenderWritesPngAndStats) {
  const std::string vol = synth("shells_48x40x32_uint8.raw", "--shape shells --dims 48x40x32");
  const std::string png = dir_.file("out.png"), stats = dir_.file("stats.json");
  const CommandResult r = run("render " + vol + " -o " + png + " --size 40x30 --frames 2 --stats " + stats +
                    " --view +z --device lavapipe");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("device: "), std::string::npos) << "the device used is printed";
  unsigned w = 0, h = 0;
  const auto pixels = sparsecast::read_png_rgba8(png, w, h);
  EXPECT_EQ(w, 40u);
  EXPECT_EQ(h, 30u);
  int bright = 0;
  for (size_t i = 0; i < pixels.size(); i += 4) bright += pixels[i] > 32;
  EXPECT_GT(bright, 50) << "the shells should be visible";
  const auto j = nlohmann::json::parse(slurp(stats));
  for (const char* key : {"device", "width", "height", "frames", "frame_ms_median", "frame_ms_min",
                          "samples_per_frame"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["width"], 40);
  EXPECT_EQ(j["height"], 30);
  EXPECT_EQ(j["frames"], 2);
  EXPECT_GT(j["frame_ms_median"].get<double>(), 0.0);
  EXPECT_LE(j["frame_ms_min"].get<double>(), j["frame_ms_median"].get<double>());
  EXPECT_GT(j["samples_per_frame"].get<uint64_t>(), 0u);
}

TEST_F(Cli, RenderAcceptsTransferFunctionFileAndCamera) {
  const std::string vol = synth("b.raw", "--shape blobs --dims 32x32x32 --type uint16 --occupancy 0.2");
  const std::string tf = dir_.file("tf.json");
  std::ofstream(tf) << R"({"points": [[0, 0, 0, 0, 0], [30000, 1, 0.5, 0, 0.4], [65535, 1, 1, 1, 1]]})";
  const CommandResult r = run("render " + vol + " --dims 32x32x32 --type uint16 -o " + dir_.file("o.png") +
                    " --tf " + tf + " --eye 16,16,-60 --at 16,16,16 --up 0,1,0 --fov 40 --size 24x24" +
                    " --sampling 2 --ert off");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir_.file("o.png")));
}

TEST_F(Cli, RenderStatsReportSkipping) {
  const std::string vol = synth("b_40x40x40_uint8.raw", "--shape blobs --dims 40x40x40 --occupancy 0.05");
  const std::string none = dir_.file("none.json"), cheb = dir_.file("cheb.json");
  ASSERT_EQ(run("render " + vol + " -o " + dir_.file("n.png") + " --size 32x32 --ess none --stats " + none).exit_code, 0);
  const CommandResult r = run("render " + vol + " -o " + dir_.file("c.png") +
                              " --size 32x32 --ess chebyshev --block 8 --stats " + cheb);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("n.png")), slurp(dir_.file("c.png"))) << "skipping changed the PNG";
  const auto n = nlohmann::json::parse(slurp(none));
  const auto c = nlohmann::json::parse(slurp(cheb));
  for (const char* key : {"ess", "samples_per_frame", "map_samples_per_frame", "distance_map_ms",
                          "occupied_block_fraction", "occupied_voxel_fraction", "skipped_samples_per_frame"})
    EXPECT_TRUE(c.contains(key)) << key;
  EXPECT_EQ(c["ess"], "chebyshev");
  EXPECT_EQ(c["block"], 8);
  EXPECT_LT(c["samples_per_frame"].get<uint64_t>(), n["samples_per_frame"].get<uint64_t>());
  EXPECT_GT(c["map_samples_per_frame"].get<uint64_t>(), 0u);
  EXPECT_EQ(n["map_samples_per_frame"].get<uint64_t>(), 0u);
  const double occupied = c["occupied_block_fraction"].get<double>();
  EXPECT_GT(occupied, 0.0);
  EXPECT_LT(occupied, 1.0);
  EXPECT_GE(c["distance_map_ms"].get<double>(), 0.0);
}

TEST_F(Cli, BenchPrintsATableAndJson) {
  const std::string vol = synth("s_32x32x32_uint8.raw", "--shape shells --dims 32x32x32");
  const std::string json = dir_.file("bench.json");
  const CommandResult r = run("bench " + vol + " --size 32x32 --frames 1 --tf ramp:60:255 --json " + json);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("cheb ms"), std::string::npos) << r.out;
  const auto j = nlohmann::json::parse(slurp(json));
  ASSERT_EQ(j["runs"].size(), 2u);
  for (const auto& run : j["runs"])
    for (const char* mode : {"block", "chebyshev"}) {
      EXPECT_TRUE(run[mode]["bit_identical_to_none"].get<bool>()) << mode;
      EXPECT_LE(run[mode]["samples_per_ray"].get<double>(), run["none"]["samples_per_ray"].get<double>());
    }
}

TEST_F(Cli, BadInputFailsWithOneLine) {
  const std::string vol = synth("v_16x16x16_uint8.raw", "--dims 16x16x16");
  const std::string out = " -o " + dir_.file("x.png");
  expect_clean_failure("render " + dir_.file("missing.raw") + out);
  expect_clean_failure("render " + vol + " --dims 16x16x15" + out);  // size mismatch
  expect_clean_failure("render " + vol + " --type int32" + out);
  expect_clean_failure("render " + vol + " --size 0x10" + out);
  expect_clean_failure("render " + vol + " --size 10" + out);
  expect_clean_failure("render " + vol + " --sampling nan" + out);
  expect_clean_failure("render " + vol + " --sampling 0" + out);
  expect_clean_failure("render " + vol + " --eye nan,0,0" + out);
  expect_clean_failure("render " + vol + " --eye 8,8,8 --at 8,8,8" + out);
  expect_clean_failure("render " + vol + " --eye 1e300,0,0" + out);
  expect_clean_failure("render " + vol + " --fov 0" + out);
  expect_clean_failure("render " + vol + " --view +q" + out);
  expect_clean_failure("render " + vol + " --tf ramp:9:1" + out);
  expect_clean_failure("render " + vol + " --tf " + dir_.file("nothing.json") + out);
  expect_clean_failure("render " + vol + " --ert maybe" + out);
  expect_clean_failure("render " + vol + " --device quantum" + out);
  expect_clean_failure("render " + vol + " --ess fast" + out);
  expect_clean_failure("render " + vol + " --filter cubic" + out);
  expect_clean_failure("render " + vol + " --block 5" + out);
  expect_clean_failure("bench " + vol + " --frames 0");
  expect_clean_failure("render " + vol + " --frames -3" + out);
  expect_clean_failure("render " + vol + " -o " + dir_.file("no/such/dir/x.png"));
  expect_clean_failure("render");
  expect_clean_failure("frobnicate");
  expect_clean_failure("synth -o " + dir_.file("s.raw") + " --dims 0x4x4");
  expect_clean_failure("synth -o " + dir_.file("s.raw") + " --shape cube");
  const std::string bad_tf = dir_.file("bad.json");
  std::ofstream(bad_tf) << "{\"points\": [[0, 0, 0, 0]]}";
  expect_clean_failure("render " + vol + " --tf " + bad_tf + out);
  // Nothing half-written is left behind by the failures above.
  for (const auto& entry : std::filesystem::directory_iterator(dir_.path()))
    EXPECT_EQ(entry.path().string().find(".tmp-"), std::string::npos) << entry.path();
  EXPECT_FALSE(std::filesystem::exists(dir_.file("x.png")));
}

TEST_F(Cli, MissingVulkanDriverOrGpuIsAClearError) {
  const std::string vol = synth("v_8x8x8_uint8.raw", "--dims 8x8x8");
  const std::string out = " -o " + dir_.file("x.png");
  // No driver at all: the loader is pointed at a manifest that does not exist.
  expect_clean_failure_env("VK_ICD_FILENAMES=/nonexistent/icd.json VK_DRIVER_FILES=/nonexistent/icd.json",
                           "render " + vol + out, "no Vulkan");
  expect_clean_failure_env("SPARSECAST_DEVICE=abacus", "render " + vol + out, "device must be");
  const CommandResult gpu = run("render " + vol + out + " --device gpu");
  if (gpu.exit_code == 0) GTEST_SKIP() << "a GPU is present, so --device gpu succeeded";
  EXPECT_EQ(gpu.exit_code, 1);
  EXPECT_NE(gpu.err.find("no GPU Vulkan device found"), std::string::npos) << gpu.err;
}

TEST_F(Cli, ConvertInfoExportAndRenderFromBrickFile) {
  const std::string vol = synth("n_70x50x33_int16.raw", "--shape noise --dims 70x50x33 --type int16");
  const std::string scv = dir_.file("n.scv");
  CommandResult r = run("convert " + vol + " -o " + scv);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("peak RSS"), std::string::npos) << r.out;
  r = run("info " + scv + " --json --tf ramp:1500:3000");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["dims"], nlohmann::json({70, 50, 33}));
  EXPECT_EQ(j["type"], "int16");
  EXPECT_GT(j["compression_ratio"].get<double>(), 1.0);
  EXPECT_LE(j["bricks_occupied"].get<uint64_t>(), j["levels"][0]["bricks"].get<uint64_t>());
  EXPECT_LE(j["bytes_resident"].get<uint64_t>(), j["bytes_dense"].get<uint64_t>());
  r = run("export " + scv + " -o " + dir_.file("back.raw"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("back.raw")), slurp(vol));
  ASSERT_EQ(run("render " + vol + " -o " + dir_.file("raw.png") + " --size 48x40").exit_code, 0);
  r = run("render " + scv + " -o " + dir_.file("scv.png") + " --size 48x40 --ess chebyshev");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(dir_.file("raw.png")), slurp(dir_.file("scv.png"))) << "brick file renders differently";
  // Existing outputs are refused without --force, and accepted with it.
  expect_clean_failure("convert " + vol + " -o " + scv);
  EXPECT_EQ(run("convert " + vol + " -o " + scv + " --force").exit_code, 0);
  expect_clean_failure("export " + scv + " -o " + dir_.file("back.raw"));
  expect_clean_failure("export " + scv + " -o " + dir_.file("l9.raw") + " --level 9");
  // Bad inputs to the brick-file commands.
  expect_clean_failure("convert " + scv + " -o " + dir_.file("again.scv"));
  expect_clean_failure("convert " + vol + " --dims 70x50x34 -o " + dir_.file("d.scv"));
  // A raw input is described as convert would write it (issue 29; before, "bad magic").
  r = run("info " + vol + " --json");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["dims"], nlohmann::json::parse("[70, 50, 33]"));
  expect_clean_failure("info " + vol + " --tf ramp:0:1");  // --tf needs the block summaries of a brick file
  std::string bytes = slurp(scv);
  std::ofstream(dir_.file("cut.scv"), std::ios::binary).write(bytes.data(), std::streamsize(bytes.size() / 3));
  expect_clean_failure("info " + dir_.file("cut.scv"));
  expect_clean_failure("render " + dir_.file("cut.scv") + " -o " + dir_.file("cut.png"));
  const size_t middle = bytes.size() / 2;  // brick payloads make up most of the file
  bytes[middle] = char(bytes[middle] ^ 0x77);
  std::ofstream(dir_.file("flip.scv"), std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
  r = run("export " + dir_.file("flip.scv") + " -o " + dir_.file("flip.raw"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("brick ("), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("flip.raw"))) << "partial output left behind";
  for (const auto& entry : std::filesystem::directory_iterator(dir_.path()))
    EXPECT_EQ(entry.path().string().find(".tmp-"), std::string::npos) << entry.path();
}

TEST_F(Cli, ConvertOmeTiffChannelKeepsItsPhysicalSizes) {
  // Two channels of 3 planes (XYZCT), 24x20 uint8, 0.5 x 0.5 x 2 µm: channel 1 is pages 3..5.
  const std::string tif = dir_.file("two.ome.tif");
  const std::string xml =
      "<OME xmlns=\"http://www.openmicroscopy.org/Schemas/OME/2016-06\"><Image ID=\"Image:0\"><Pixels ID=\"Pixels:0\" "
      "DimensionOrder=\"XYZCT\" Type=\"uint8\" SizeX=\"24\" SizeY=\"20\" SizeZ=\"3\" SizeC=\"2\" SizeT=\"1\" "
      "PhysicalSizeX=\"0.5\" PhysicalSizeY=\"0.5\" PhysicalSizeZ=\"2\"/></Image></OME>";
  TIFF* out = TIFFOpen(tif.c_str(), "w");
  ASSERT_NE(out, nullptr);
  std::vector<uint8_t> page(24 * 20);
  for (uint32_t p = 0; p < 6; ++p) {
    TIFFSetField(out, TIFFTAG_IMAGEWIDTH, 24u);
    TIFFSetField(out, TIFFTAG_IMAGELENGTH, 20u);
    TIFFSetField(out, TIFFTAG_BITSPERSAMPLE, uint16_t(8));
    TIFFSetField(out, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(out, TIFFTAG_ROWSPERSTRIP, 20u);
    if (p == 0) TIFFSetField(out, TIFFTAG_IMAGEDESCRIPTION, xml.c_str());
    std::fill(page.begin(), page.end(), uint8_t(p < 3 ? 10 : 200 + p));
    TIFFWriteEncodedStrip(out, 0, page.data(), tmsize_t(page.size()));
    TIFFWriteDirectory(out);
  }
  TIFFClose(out);
  // Without --channel both channels are kept: the value range is over both.
  CommandResult r = run("convert " + tif + " -o " + dir_.file("both.scv"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto both = nlohmann::json::parse(run("info " + dir_.file("both.scv") + " --json").out);
  EXPECT_EQ(both["value_range"], nlohmann::json({10.0, 205.0}));
  ASSERT_EQ(both["channels"].size(), 2u);
  EXPECT_EQ(both["channels"][1]["range"], nlohmann::json({203.0, 205.0}));
  r = run("convert " + tif + " -o " + dir_.file("c.scv") + " --channel 1");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run("info " + dir_.file("c.scv") + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["dims"], nlohmann::json({24, 20, 3}));
  EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 0.5, 2.0}));
  EXPECT_EQ(j["value_range"], nlohmann::json({203.0, 205.0}));  // channel 1 only
  // The command line's spacing wins over the file's; --channel needs a TIFF.
  ASSERT_EQ(run("convert " + tif + " -o " + dir_.file("s.scv") + " --channel 0 --spacing 1,1,1").exit_code, 0);
  EXPECT_EQ(nlohmann::json::parse(run("info " + dir_.file("s.scv") + " --json").out)["spacing"],
            nlohmann::json({1.0, 1.0, 1.0}));
  const std::string vol = synth("n_8x8x8_uint8.raw", "--shape noise --dims 8x8x8 --type uint8");
  expect_clean_failure("convert " + vol + " -o " + dir_.file("r.scv") + " --channel 0");
}

TEST_F(Cli, ConvertsTheSharedNrrdToItsPublishedChecksum) {
  const std::string nrrd = std::string(SPARSECAST_SHARED_DATA) + "/niivue_flair_nrrd_mri/FLAIR.nrrd";
  if (!std::filesystem::exists(nrrd)) GTEST_SKIP() << "shared data not found at " << nrrd;
  ASSERT_EQ(run("convert " + nrrd + " -o " + dir_.file("f.scv")).exit_code, 0);
  ASSERT_EQ(run("export " + dir_.file("f.scv") + " -o " + dir_.file("f.raw")).exit_code, 0);
  // meta.json of that folder gives the sha256 of the decoded voxels.
  const std::string sum = dir_.file("sum");
  ASSERT_EQ(std::system(("sha256sum " + dir_.file("f.raw") + " > " + sum).c_str()), 0);
  EXPECT_EQ(slurp(sum).substr(0, 64), "2bfaac9f843f192a8a026b5e1ac02fa3c74f1aaa53f153fdaf4727b58f0bb706");
}

TEST_F(Cli, FullDiskRemovesThePartialOutput) {
  // A 1 MiB tmpfs stands in for a full disk; mounting needs root, so elsewhere the test skips.
  const std::string mount_point = dir_.file("small-disk");
  std::filesystem::create_directory(mount_point);
  if (std::system(("mount -t tmpfs -o size=1m tmpfs " + mount_point + " 2>/dev/null").c_str()) != 0)
    GTEST_SKIP() << "cannot mount a small tmpfs here (needs root), so a full disk cannot be simulated";
  const std::string vol = synth("noise_128x128x128_uint8.raw", "--shape noise --dims 128x128x128");
  const CommandResult r = run("convert " + vol + " -o " + mount_point + "/full.scv");
  const CommandResult e = run("synth -o " + mount_point + "/big_128x128x128_uint8.raw --dims 128x128x128");
  std::vector<std::string> left;
  for (const auto& entry : std::filesystem::directory_iterator(mount_point)) left.push_back(entry.path().string());
  std::system(("umount " + mount_point).c_str());
  EXPECT_EQ(r.exit_code, 1) << r.out << r.err;
  EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("partial output removed"), std::string::npos) << r.err;
  EXPECT_EQ(e.exit_code, 1) << e.err;
  EXPECT_TRUE(left.empty()) << left.front();
}

TEST_F(Cli, RendersASharedVolumeWhenPresent) {
  const std::string path = std::string(SPARSECAST_SHARED_DATA) +
                           "/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "shared data not found at " << path;
  const CommandResult r = run("render " + path + " -o " + dir_.file("beetle.png") + " --view +z --size 104x52");
  EXPECT_EQ(r.exit_code, 0) << r.err;
}

// Sparse residency from the command line: the report keys, a budget below the needed set, the
// bad-input cases, and a corrupt brick that is reported while the frame still renders.
TEST_F(Cli, SparseResidencyReportBudgetAndCorruptBrick) {
  const std::string vol = synth("s_200x100x70_uint8.raw", "--shape shells --dims 200x100x70 --type uint8");
  const std::string scv = dir_.file("s.scv");
  ASSERT_EQ(run("convert " + vol + " -o " + scv).exit_code, 0);
  const std::string stats = dir_.file("s.json");
  // --filter exact here and below: residency never changes a bit of the exact mode (see
  // Coverage.* for the linear filter's note).
  CommandResult r = run("render " + scv + " -o " + dir_.file("s.png") + " --size 48x40 --tf ramp:60:255 --filter exact --stats " + stats);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("sparse residency"), std::string::npos) << r.err;
  // The default budget is lowered on lavapipe to the pages vm.max_map_count allows (where it is
  // the kernel's default), but the note says so only where that leaves bricks out (issue 31).
  EXPECT_EQ(r.err.find("vm.max_map_count"), std::string::npos) << r.err;
  auto j = nlohmann::json::parse(slurp(stats));
  EXPECT_EQ(j["residency"], "sparse");
  for (const char* key : {"bricks_total", "bricks_occupied", "bricks_resident", "bytes_dense", "bytes_resident",
                          "budget_bytes", "bricks_missing", "upload_mb_per_s", "binds_per_s", "time_to_first_frame_ms"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["bricks_resident"], j["bricks_occupied"]);
  EXPECT_LT(j["bytes_resident"].get<uint64_t>(), j["bytes_dense"].get<uint64_t>());
  EXPECT_EQ(j["bricks_missing"], 0);
  const uint64_t needed = j["bricks_occupied"].get<uint64_t>();
  ASSERT_GT(needed, 2u);
  ASSERT_EQ(run("render " + vol + " -o " + dir_.file("raw.png") + " --size 48x40 --tf ramp:60:255 --filter exact").exit_code, 0);
  EXPECT_EQ(slurp(dir_.file("raw.png")), slurp(dir_.file("s.png"))) << "sparse renders differently from dense";

  // A budget that holds the maps and a few pages: bricks and maps stay within it, the rest of the
  // needed bricks are reported missing.
  r = run("render " + scv + " -o " + dir_.file("b.png") + " --size 48x40 --tf ramp:60:255 --budget 448K --stats " + stats);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(slurp(stats));
  EXPECT_EQ(j["budget_bytes"], 448 * 1024);
  EXPECT_LE(j["bytes_resident"].get<uint64_t>() + j["overhead_bytes"].get<uint64_t>(), 448u * 1024);
  EXPECT_GT(j["bricks_missing"].get<uint64_t>(), 0u);
  // The block size is chosen for the budget (plan_stream): the needed set is that run's own.
  EXPECT_EQ(j["bricks_missing"].get<uint64_t>(),
            j["bricks_occupied"].get<uint64_t>() - j["bricks_resident"].get<uint64_t>());
  expect_clean_failure("render " + scv + " -o " + dir_.file("x.png") + " --budget 2K");  // not even the maps
  // Enough for the maps but no complete image: refused, naming the smallest budget that draws
  // one, and that budget works (after the device is up, so the device line comes first).
  r = run("render " + scv + " -o " + dir_.file("x.png") + " --size 48x40 --tf ramp:60:255 --budget 16K");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  const size_t at = r.err.find("at least ");
  ASSERT_NE(at, std::string::npos) << r.err;
  const std::string smallest = r.err.substr(at + 9, r.err.find(" KiB", at) - at - 9) + "K";
  EXPECT_FALSE(std::filesystem::exists(dir_.file("x.png")));
  r = run("render " + scv + " -o " + dir_.file("x.png") + " --size 48x40 --tf ramp:60:255 --budget " + smallest +
          " --stats " + stats);
  ASSERT_EQ(r.exit_code, 0) << smallest << ": " << r.err;
  j = nlohmann::json::parse(slurp(stats));
  EXPECT_LE(j["bytes_resident"].get<uint64_t>() + j["overhead_bytes"].get<uint64_t>(), j["budget_bytes"].get<uint64_t>());

  expect_clean_failure("render " + scv + " -o " + dir_.file("x.png") + " --budget lots");
  expect_clean_failure("render " + scv + " -o " + dir_.file("x.png") + " --budget 0");
  expect_clean_failure("render " + scv + " -o " + dir_.file("x.png") + " --residency sparse --ess none");
  expect_clean_failure("render " + scv + " -o " + dir_.file("x.png") + " --residency maybe");
  expect_clean_failure("render " + vol + " -o " + dir_.file("x.png") + " --residency sparse");

  // Corrupt one needed brick's payload: the render warns, leaves it out and still succeeds.
  auto bad = sparsecast::test_support::ScvPatch::load(scv);
  ASSERT_TRUE(bad.corrupt_brick_payload(0, 60));
  bad.save(dir_.file("bad.scv"));
  r = run("render " + dir_.file("bad.scv") + " -o " + dir_.file("bad.png") + " --size 48x40 --tf ramp:60:255 --stats " + stats);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(r.signalled);
  EXPECT_NE(r.err.find("could not be read"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("checksum mismatch"), std::string::npos) << r.err;
  j = nlohmann::json::parse(slurp(stats));
  EXPECT_EQ(j["bricks_failed"], 1);
  EXPECT_EQ(j["bricks_missing"], 1);
  EXPECT_TRUE(std::filesystem::exists(dir_.file("bad.png")));
}

// --progressive streams the fine bricks in batches, nearest first: the missing count falls to
// what the budget leaves out, and the last frame equals the one-shot render, with and without a
// coarse stand-in.
TEST_F(Cli, ProgressiveStreamingEndsInTheOneShotImage) {
  const std::string vol = synth("p_256x128x96_uint8.raw", "--shape shells --dims 256x128x96 --type uint8");
  const std::string scv = dir_.file("p.scv");
  ASSERT_EQ(run("convert " + vol + " -o " + scv).exit_code, 0);
  for (const std::string budget : {"", " --budget 2M --block 4"}) {  // B = 4: maps take most of 2M
    const std::string common = " --size 48x40 --tf ramp:60:255" + budget;
    ASSERT_EQ(run("render " + scv + " -o " + dir_.file("once.png") + common).exit_code, 0);
    const std::string stats = dir_.file("p.json");
    const CommandResult r =
        run("render " + scv + " -o " + dir_.file("prog.png") + common + " --progressive 3 --stats " + stats);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(slurp(dir_.file("once.png")), slurp(dir_.file("prog.png"))) << "budget:" << budget;
    const auto j = nlohmann::json::parse(slurp(stats));
    ASSERT_EQ(j["progressive"].size(), 4u);
    EXPECT_EQ(j["progressive"][0]["bricks_resident"], 0);
    uint64_t last = ~0ull;
    for (const auto& step : j["progressive"]) {
      EXPECT_LE(step["bricks_missing"].get<uint64_t>(), last);
      last = step["bricks_missing"].get<uint64_t>();
    }
    EXPECT_EQ(last, j["bricks_missing"].get<uint64_t>());
    if (!budget.empty()) {
      EXPECT_GT(last, 0u);
      EXPECT_FALSE(j["coarse_level"].is_null());
    }
  }
  expect_clean_failure("render " + vol + " -o " + dir_.file("x.png") + " --progressive 2");
}
