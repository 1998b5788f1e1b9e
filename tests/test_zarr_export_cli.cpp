// `sparsecast export --format ome-zarr`: read back with zarr-python, NGFF 0.4 rules, and every
// way the command must fail without leaving anything behind.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <nlohmann/json.hpp>
#include <sstream>

#include "scv_patch.hpp"
#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace {

namespace fs = std::filesystem;

using sparsecast::test_support::slurp;
using Result = sparsecast::test_support::CommandResult;

class ZarrExportCli : public ::testing::Test {
 protected:
  Result sh(const std::string& command) {
    return sparsecast::test_support::run_shell(command, dir_.path());
  }
  Result run(const std::string& args) { return sh(std::string(SPARSECAST_EXE) + " " + args); }
  // synth SHAPE DIMS TYPE (+ `extra`) -> convert -> STEM.scv (the raw file removed).
  std::string make_scv(const std::string& stem, const std::string& shape, const std::string& dims,
                       const std::string& type, const std::string& extra = "") {
    const std::string raw = dir_.file(stem + "_" + dims + "_" + type + ".raw"), scv = dir_.file(stem + ".scv");
    EXPECT_EQ(run("synth -o " + raw + " --shape " + shape + " --dims " + dims + " --type " + type + " " + extra).exit_code, 0);
    const Result r = run("convert " + raw + " -o " + scv);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    fs::remove(raw);
    return scv;
  }
  std::set<std::string> listing() const {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_.path())) names.insert(e.path().filename().string());
    return names;
  }
  // Exit 1 or 2, one line on stderr with "error" and `words`, and the directory as it was.
  void expect_clean_failure(const std::string& args, const std::string& words) {
    const std::set<std::string> before = listing();
    const Result r = run(args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code;
    EXPECT_NE(r.err.find("error"), std::string::npos) << args << ": " << r.err;
    EXPECT_NE(r.err.find(words), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
    EXPECT_EQ(listing(), before) << args << ": something was left behind";
  }
  sparsecast::test_support::TempDir dir_;
};

size_t count_files(const fs::path& dir) {
  size_t n = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir)) n += e.is_regular_file();
  return n;
}

}  // namespace

TEST_F(ZarrExportCli, V04ReadsBackWithZarrPythonEqualToEveryLevel) {
  if (const std::string why = sparsecast::test_support::python_missing({"zarr", "numcodecs", "numpy"}); !why.empty())
    GTEST_SKIP() << why;
  // Odd dims, uint16 (32^3 bricks): levels 70x45x33, 35x23x17, 18x12x9. Sparse blobs, so that
  // some chunks are all zero and not stored.
  const std::string scv = make_scv("b", "blobs", "70x45x33", "uint16", "--occupancy 0.03");
  std::string raws;
  for (int l = 0; l < 3; ++l) {
    const std::string raw = dir_.file("l" + std::to_string(l) + ".raw");
    ASSERT_EQ(run("export " + scv + " --level " + std::to_string(l) + " -o " + raw).exit_code, 0);
    raws += " " + raw;
  }
  ASSERT_NE(run("export " + scv + " --level 3 -o " + dir_.file("l3.raw")).exit_code, 0) << "more than 3 levels";
  const std::string check = std::string("/usr/bin/python3 ") + SPARSECAST_SOURCE_DIR + "/tests/check_ome_zarr_v04.py ";
  struct Case {
    std::string options;
    bool sparse;  // some chunks all zero
  };
  for (const Case& c : {Case{"", true}, Case{"--chunk 20,16,8 --compressor zstd", true},
                        Case{"--compressor zlib --clevel 1", true}, Case{"--compressor none", true}}) {
    const std::string store = dir_.file("out.ome.zarr");
    fs::remove_all(store);
    const Result r = run("export " + scv + " -o " + store + " " + c.options);  // .ome.zarr picks ome-zarr
    ASSERT_EQ(r.exit_code, 0) << c.options << ": " << r.err;
    EXPECT_NE(r.out.find("3 levels"), std::string::npos) << r.out;
    // Level 0: the .scv spacing (1, raw input) and origin (0).
    // Spacing 1, origin 0: level 0's voxel centres at 0.5 (NGFF translations place centres).
    const Result py = sh(check + store + " '<u2' '[1, 1, 1]' '[0.5, 0.5, 0.5]'" + raws);
    EXPECT_EQ(py.exit_code, 0) << c.options << ": " << py.out << py.err;
    EXPECT_NE(py.out.find("OK 3 levels"), std::string::npos) << py.out << py.err;
    const auto zarray = nlohmann::json::parse(slurp(store + "/0/.zarray"));
    EXPECT_EQ(zarray["dimension_separator"], "/");
    EXPECT_EQ(zarray["dtype"], "<u2");
    if (c.options.empty()) {
      EXPECT_EQ(zarray["chunks"], nlohmann::json::parse("[32, 32, 32]"));
      EXPECT_EQ(zarray["compressor"]["id"], "blosc");
      EXPECT_EQ(zarray["compressor"]["cname"], "zstd");
      // Level 0 has 3x2x2 chunks; metadata files aside, fewer chunk files than chunks.
      EXPECT_TRUE(fs::exists(store + "/0/0/0/0") || fs::exists(store + "/0/1/1/2"));
    }
    size_t chunk_total = 0;
    for (int l = 0; l < 3; ++l) {
      const auto a = nlohmann::json::parse(slurp(store + "/" + std::to_string(l) + "/.zarray"));
      size_t n = 1;
      for (int k = 0; k < 3; ++k) n *= (a["shape"][k].get<size_t>() + a["chunks"][k].get<size_t>() - 1) / a["chunks"][k].get<size_t>();
      chunk_total += n;
    }
    const size_t files = count_files(store) - 2 - 3;  // .zgroup, .zattrs, 3 .zarray
    if (c.sparse) {
      EXPECT_LT(files, chunk_total) << c.options << ": no empty chunk was left out";
    }
  }
  // The whole listing: the store and the inputs, no temporary directory.
  for (const std::string& name : listing()) EXPECT_EQ(name.find(".tmp-"), std::string::npos) << name;
}

TEST_F(ZarrExportCli, V05GroupAndArrayMetadata) {
  const std::string scv = make_scv("h", "heart", "100x70x40", "uint8");
  const std::string store = dir_.file("h.zarr");
  const Result r = run("export " + scv + " -o " + store + " --zarr-version 3");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto group = nlohmann::json::parse(slurp(store + "/zarr.json"));
  EXPECT_EQ(group["zarr_format"], 3);
  EXPECT_EQ(group["attributes"]["ome"]["version"], "0.5");
  const auto& ms = group["attributes"]["ome"]["multiscales"][0];
  EXPECT_FALSE(ms.contains("version"));
  EXPECT_EQ(ms["datasets"][1]["coordinateTransformations"][0]["scale"], nlohmann::json::parse("[2.0, 2.0, 2.0]"));
  // Level 1: voxel 0 spans level-0 voxels 0..1 from the origin 0, its centre at 1.
  EXPECT_EQ(ms["datasets"][1]["coordinateTransformations"][1]["translation"], nlohmann::json::parse("[1.0, 1.0, 1.0]"));
  const auto a = nlohmann::json::parse(slurp(store + "/0/zarr.json"));
  EXPECT_EQ(a["shape"], nlohmann::json::parse("[40, 70, 100]"));
  EXPECT_EQ(a["data_type"], "uint8");
  EXPECT_EQ(a["dimension_names"], nlohmann::json::parse(R"(["z", "y", "x"])"));
  // Brick 64x32x32; shard 4 chunks per axis, shrunk to the chunks the level needs: 128x96x64.
  EXPECT_EQ(a["chunk_grid"]["configuration"]["chunk_shape"], nlohmann::json::parse("[64, 96, 128]"));
  EXPECT_EQ(a["codecs"][0]["configuration"]["chunk_shape"], nlohmann::json::parse("[32, 32, 64]"));
  EXPECT_EQ(a["codecs"][0]["configuration"]["codecs"][1]["name"], "zstd");
  EXPECT_TRUE(fs::exists(store + "/0/c/0/0/0"));
  // --levels keeps the first N levels (100x70x40 uint8 has 3).
  ASSERT_TRUE(fs::exists(store + "/2/zarr.json"));
  const std::string two = dir_.file("two.zarr");
  ASSERT_EQ(run("export " + scv + " -o " + two + " --zarr-version 3 --levels 2").exit_code, 0);
  EXPECT_EQ(nlohmann::json::parse(slurp(two + "/zarr.json"))["attributes"]["ome"]["multiscales"][0]["datasets"].size(), 2u);
  EXPECT_TRUE(fs::exists(two + "/1/zarr.json"));
  EXPECT_FALSE(fs::exists(two + "/2"));
}

TEST_F(ZarrExportCli, BadOptionsAndOutputsFailInOneLineLeavingNothing) {
  const std::string scv = make_scv("s", "heart", "70x45x33", "uint8");
  const std::string out = dir_.file("o.zarr");
  expect_clean_failure("export " + scv + " -o " + out + " --zarr-version 3 --chunk 32,32,32 --shard 48,32,32",
                       "not a multiple of the chunk");
  expect_clean_failure("export " + scv + " -o " + out + " --shard 128,128,128", "--shard needs --zarr-version 3");
  expect_clean_failure("export " + scv + " -o " + out + " --zarr-version 3 --compressor zlib", "not a Zarr v3 codec");
  expect_clean_failure("export " + scv + " -o " + out + " --zarr-version 5", "--zarr-version");
  expect_clean_failure("export " + scv + " -o " + out + " --chunk 32,0,32", "--chunk");
  expect_clean_failure("export " + scv + " -o " + out + " --compressor lzma", "--compressor");
  expect_clean_failure("export " + scv + " -o " + out + " --level 1", "--level");
  expect_clean_failure("export " + scv + " -o " + dir_.file("r.raw") + " --chunk 32,32,32", "--format ome-zarr");
  expect_clean_failure("export " + scv + " -o " + dir_.file("missing/o.zarr"), "does not exist");
  // An existing output is kept without --force, replaced with it.
  fs::create_directory(out);
  std::ofstream(out + "/mine") << "x";
  expect_clean_failure("export " + scv + " -o " + out, "exists");
  EXPECT_TRUE(fs::exists(out + "/mine"));
  const Result r = run("export " + scv + " -o " + out + " --force");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(fs::exists(out + "/mine"));
  EXPECT_TRUE(fs::exists(out + "/.zattrs"));
  fs::remove_all(out);
  // An unwritable directory (root may write anywhere but /sys).
  if (::geteuid() == 0) {
    expect_clean_failure("export " + scv + " -o /sys/sparsecast-test.zarr", "cannot write");
    EXPECT_FALSE(fs::exists("/sys/sparsecast-test.zarr"));
  } else {
    const std::string ro = dir_.file("ro");
    fs::create_directory(ro);
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    expect_clean_failure("export " + scv + " -o " + ro + "/o.zarr", "cannot write");
    EXPECT_TRUE(fs::is_empty(ro));
    fs::permissions(ro, fs::perms::owner_all);
  }
}

TEST_F(ZarrExportCli, CorruptBrickNamesTheBrickAndLeavesNoOutput) {
  const std::string scv = make_scv("c", "heart", "70x45x33", "uint8");
  auto p = sparsecast::test_support::ScvPatch::load(scv);
  ASSERT_TRUE(p.corrupt_brick_payload(0, 1));
  p.save(dir_.file("bad.scv"));
  for (const char* version : {"2", "3"})
    expect_clean_failure("export " + dir_.file("bad.scv") + " -o " + dir_.file("bad.zarr") + " --zarr-version " + version,
                         "of level 0 is corrupt");
  EXPECT_FALSE(fs::exists(dir_.file("bad.zarr")));
}

TEST_F(ZarrExportCli, SigintRemovesTheTemporaryStore) {
  // Noise at gzip 9 takes seconds to export: long enough to be interrupted mid-way.
  const std::string scv = make_scv("n", "noise", "384x384x384", "uint8");
  const std::string out = dir_.file("n.zarr");
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open("/dev/null", O_WRONLY);
    dup2(fd, 1);
    dup2(fd, 2);
    execl(SPARSECAST_EXE, SPARSECAST_EXE, "export", scv.c_str(), "-o", out.c_str(), "--compressor", "gzip",
          "--clevel", "9", nullptr);
    _exit(127);
  }
  // Wait until the temporary store holds chunk files, then interrupt.
  bool seen = false;
  for (int i = 0; i < 20000 && !seen; ++i) {
    for (const auto& e : fs::directory_iterator(dir_.path()))
      if (e.path().filename().string().find(".tmp-") != std::string::npos && fs::exists(e.path() / "0" / "0" / "0"))
        seen = true;
    if (!seen) ::usleep(500);
  }
  ASSERT_TRUE(seen) << "no temporary store appeared";
  ::usleep(20000);
  ASSERT_EQ(::kill(pid, SIGINT), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status)) << "export finished before the signal (exit " << WEXITSTATUS(status) << ")";
  EXPECT_EQ(WTERMSIG(status), SIGINT);
  EXPECT_FALSE(fs::exists(out));
  for (const std::string& name : listing()) EXPECT_EQ(name.find(".tmp-"), std::string::npos) << name;
}

// export -> convert round trip through the project's own reader, both versions: every level's
// voxels, the spacing and the origin come back (the writer places NGFF voxel centres at
// origin + scale / 2, the reader takes origin = translation - scale / 2). Needs no Python.
TEST_F(ZarrExportCli, V04AndV05RoundTripThroughTheReaderWithSpacingAndOrigin) {
  // A NRRD with spacing (0.5, 0.25, 2) and its first sample's centre at (1.25, -2, 4): .scv origin
  // (1, -2.125, 3).
  const std::string nrrd = dir_.file("v.nrrd");
  {
    std::ofstream f(nrrd, std::ios::binary);
    f << "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 70 45 33\nspace: left-posterior-superior\n"
      << "space directions: (0.5,0,0) (0,0.25,0) (0,0,2)\nspace origin: (1.25,-2,4)\nendian: little\nencoding: raw\n\n";
    for (uint32_t i = 0; i < 70u * 45 * 33; ++i) {
      const uint16_t v = uint16_t((i * 2654435761u) >> 20);  // every voxel different-ish
      f.write(reinterpret_cast<const char*>(&v), 2);
    }
  }
  const std::string scv = dir_.file("v.scv");
  ASSERT_EQ(run("convert " + nrrd + " -o " + scv).exit_code, 0);
  std::vector<std::string> level_raw;
  for (int l = 0; l < 3; ++l) {
    level_raw.push_back(dir_.file("l" + std::to_string(l) + ".raw"));
    ASSERT_EQ(run("export " + scv + " --level " + std::to_string(l) + " -o " + level_raw.back()).exit_code, 0);
  }
  for (const char* version : {"2", "3"}) {
    SCOPED_TRACE(std::string("zarr version ") + version);
    const std::string store = dir_.file(std::string("v") + version + ".ome.zarr");
    const Result e = run("export " + scv + " -o " + store + " --zarr-version " + version);
    ASSERT_EQ(e.exit_code, 0) << e.err;
    for (int l = 0; l < 3; ++l) {
      const std::string back = dir_.file("back.scv"), raw = dir_.file("back.raw");
      const Result c = run("convert " + store + " --level " + std::to_string(l) + " -o " + back + " --force");
      ASSERT_EQ(c.exit_code, 0) << c.err;
      ASSERT_EQ(run("export " + back + " -o " + raw + " --force").exit_code, 0);
      EXPECT_TRUE(slurp(raw) == slurp(level_raw[l])) << "level " << l << " differs after the round trip";
      const auto info = nlohmann::json::parse(run("info --json " + back).out);
      const double f = double(1 << l);
      EXPECT_EQ(info["spacing"], nlohmann::json({0.5 * f, 0.25 * f, 2.0 * f})) << "level " << l;
      // Every level's voxel 0 has its corner at the origin.
      EXPECT_EQ(info["origin"], nlohmann::json({1.0, -2.125, 3.0})) << "level " << l;
    }
  }
}
