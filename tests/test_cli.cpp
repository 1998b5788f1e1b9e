// End-to-end tests of the `sparsecast` command: what a user or a script sees.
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
#include "test_helpers.hpp"

namespace {

struct CommandResult {
  int exit_code = -1;
  bool signalled = false;
  std::string out, err;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class Cli : public ::testing::Test {
 protected:
  CommandResult run(const std::string& args) { return run_env("", args); }
  CommandResult run_env(const std::string& env, const std::string& args) {
    const std::string out = dir_.file("stdout"), err = dir_.file("stderr");
    const std::string command =
        (env.empty() ? "" : "env " + env + " ") + SPARSECAST_EXE + " " + args + " >" + out + " 2>" + err;
    const int status = std::system(command.c_str());
    CommandResult r;
    r.signalled = WIFSIGNALED(status);
    r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(out);
    r.err = slurp(err);
    return r;
  }
  // A bad-input run: exit 1 or 2, no signal, and exactly one line on stderr that says "error".
  void expect_clean_failure(const std::string& args) {
    const CommandResult r = run(args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code;
    EXPECT_NE(r.err.find("error"), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
  }
  void expect_clean_failure_env(const std::string& env, const std::string& args,
                                const std::string& message) {
    const CommandResult r = run_env(env, args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_EQ(r.exit_code, 1) << env << " " << args << ": " << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
  std::string synth(const std::string& name, const std::string& args) {
    const std::string path = dir_.file(name);
    const CommandResult r = run("synth -o " + path + " " + args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return path;
  }
  sparsecast::test_support::TempDir dir_;
};

}  // namespace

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

// --- Scene files and the sweep (issue 6) ---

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
  std::set<std::string> parameters;
  double block_rmse = -1;
  for (const auto& row : report["rows"]) {
    parameters.insert(row["parameter"].get<std::string>());
    const double e = row["error"]["rmse"].get<double>();
    if (row["parameter"] == "sampling") rmse[row["value"].get<std::string>()] = e;
    if (row["parameter"] == "block") {
      // Skipping is exact: the block size changes time, never the image.
      if (block_rmse >= 0) {
        EXPECT_EQ(e, block_rmse);
      }
      block_rmse = e;
    }
    EXPECT_GT(row["frame_ms_median"].get<double>(), 0.0);
  }
  EXPECT_EQ(parameters, (std::set<std::string>{"sampling", "block", "filter", "level", "precision"}));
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
