// Inputs that lost data silently or failed with internal-error texts (issue 27), end to end:
// `convert --allow-truncated`, symlink loops where readers touch the file system, dims that are
// too large, and the short form of tools/hostile_inputs.py. Each error is one line naming the file.
#include <gtest/gtest.h>
#include <tiffio.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using sparsecast::test_support::CommandResult;

namespace {

class HostileInputs : public ::testing::Test {
 protected:
  CommandResult run(const std::string& args) {
    return sparsecast::test_support::run_shell(std::string(SPARSECAST_EXE) + " " + args, dir_.path());
  }
  // A one-line error (exit 1 or 2) holding each of `words`, and no output left behind.
  void expect_error(const CommandResult& r, std::initializer_list<std::string> words, const std::string& output = "") {
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << r.exit_code << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
    for (const std::string& w : words) EXPECT_NE(r.err.find(w), std::string::npos) << "'" << w << "' not in: " << r.err;
    if (!output.empty()) {
      EXPECT_FALSE(fs::exists(output)) << output;
    }
  }
  // A 3-page uint8 TIFF of 16x12 pages, one strip each (libtiff writes each page's data before its IFD).
  std::string three_pages(const std::string& name) {
    const std::string path = dir_.file(name);
    TIFF* tif = TIFFOpen(path.c_str(), "w");
    std::vector<uint8_t> page(16 * 12);
    for (int z = 0; z < 3; ++z) {
      for (size_t i = 0; i < page.size(); ++i) page[i] = uint8_t(i + 40 * z);
      TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, 16u);
      TIFFSetField(tif, TIFFTAG_IMAGELENGTH, 12u);
      TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, uint16_t(8));
      TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, uint16_t(1));
      TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
      TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 12u);
      TIFFWriteEncodedStrip(tif, 0, page.data(), tmsize_t(page.size()));
      TIFFWriteDirectory(tif);
    }
    TIFFClose(tif);
    return path;
  }
  sparsecast::test_support::TempDir dir_;
};

}  // namespace

TEST_F(HostileInputs, TruncatedTiffIsAnErrorUnlessAllowTruncatedThenAWarningWithTheSliceCount) {
  const std::string whole = three_pages("whole.tif"), cut = dir_.file("cut.tif"), out = dir_.file("cut.scv");
  const std::string bytes = sparsecast::test_support::slurp(whole);
  std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() * 60 / 100);
  expect_error(run("convert " + cut + " -o " + out), {"'" + cut + "' page 1 is truncated", "--allow-truncated"}, out);
  const CommandResult allowed = run("convert " + cut + " -o " + out + " --allow-truncated");
  ASSERT_EQ(allowed.exit_code, 0) << allowed.err;
  EXPECT_NE(allowed.err.find("warning: '" + cut + "' page 1 is truncated"), std::string::npos) << allowed.err;
  EXPECT_NE(allowed.err.find("1 slice read"), std::string::npos) << allowed.err;
  const CommandResult info = run("info --json " + out);
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const nlohmann::json j = nlohmann::json::parse(info.out);
  EXPECT_EQ(j["dims"], nlohmann::json({16, 12, 1}));
  EXPECT_NE(j["metadata"]["source_metadata"]["notes"].dump().find("--allow-truncated"), std::string::npos) << info.out;
}

TEST_F(HostileInputs, SymlinkLoopsAreOneLineErrorsNamingThePath) {
  // A TIFF file, a slice of a TIFF stack, a Zarr array's .zarray, a raw file: each a link to itself.
  fs::create_symlink("loop.tif", dir_.file("loop.tif"));
  expect_error(run("convert " + dir_.file("loop.tif") + " -o " + dir_.file("a.scv")),
               {dir_.file("loop.tif"), "Too many levels of symbolic links"});
  fs::create_directory(dir_.file("stack"));
  three_pages("stack/z0.tif");
  fs::create_symlink("z1.tif", dir_.file("stack/z1.tif"));
  expect_error(run("convert " + dir_.file("stack") + " -o " + dir_.file("b.scv")),
               {dir_.file("stack/z1.tif"), "Too many levels of symbolic links"});
  fs::create_directory(dir_.file("arr.zarr"));
  fs::create_symlink(".zarray", dir_.file("arr.zarr/.zarray"));
  expect_error(run("convert " + dir_.file("arr.zarr") + " -o " + dir_.file("c.scv")),
               {dir_.file("arr.zarr/.zarray"), "Too many levels of symbolic links"});
  expect_error(run("convert " + dir_.file("arr.zarr/.zarray") + " -o " + dir_.file("c.scv")),
               {dir_.file("arr.zarr/.zarray"), "Too many levels of symbolic links"});
  fs::create_symlink("v_2x2x2_uint8.raw", dir_.file("v_2x2x2_uint8.raw"));
  expect_error(run("convert " + dir_.file("v_2x2x2_uint8.raw") + " -o " + dir_.file("d.scv")),
               {dir_.file("v_2x2x2_uint8.raw"), "Too many levels of symbolic links"});
}

TEST_F(HostileInputs, UnreadableInputsNameThePathAndTheReason) {
  if (::geteuid() == 0) GTEST_SKIP() << "root reads files whatever their mode";
  const std::string tif = three_pages("locked.tif");
  fs::permissions(tif, fs::perms::none);
  expect_error(run("convert " + tif + " -o " + dir_.file("a.scv")), {tif, "Permission denied"});
}

TEST_F(HostileInputs, DimsThatFitTheSyntaxButNotMemoryAreTooLargeNotMalformed) {
  std::ofstream(dir_.file("e.raw")) << "";
  const CommandResult r = run("convert " + dir_.file("e.raw") + " --dims 1073741824x1073741824x8 --type uint8 -o " +
                              dir_.file("e.scv"));
  expect_error(r, {"too large"});
  EXPECT_EQ(r.err.find("must look like"), std::string::npos) << r.err;
  expect_error(run("convert " + dir_.file("e.raw") + " --dims 4294967296x1x1 --type uint8 -o " + dir_.file("e.scv")),
               {"dimension 4294967296", "is too large (at most 4294967295)"});
  expect_error(run("convert " + dir_.file("e.raw") + " --dims 12x1 --type uint8 -o " + dir_.file("e.scv")),
               {"must look like WxHxD"});
}

// The input families of tools/hostile_inputs.py, short form (a few cases of each), in well under
// two minutes: every case a correct result or one error line.
TEST_F(HostileInputs, HostileInputsScriptShortFormPasses) {
  if (const std::string why = sparsecast::test_support::python_missing({"tifffile", "nibabel", "numpy"}); !why.empty())
    GTEST_SKIP() << why;
  const std::string script = std::string(SPARSECAST_SOURCE_DIR) + "/tools/hostile_inputs.py";
  const CommandResult r = sparsecast::test_support::run_shell(
      "timeout 110 " + sparsecast::test_support::fixture_python() + " " + script + " --short --exe " + SPARSECAST_EXE,
      dir_.path());
  EXPECT_EQ(r.exit_code, 0) << r.out.substr(r.out.size() > 4000 ? r.out.size() - 4000 : 0) << r.err;
  EXPECT_NE(r.out.find(" passed, 0 failed"), std::string::npos) << r.out;
}
