// Issue 29 item 1: every command opens every format convert reads. For a NIfTI .nii.gz (nibabel),
// a TIFF stack and a 2-channel OME-TIFF (tifffile), a NRRD, a Zarr v2 array and a 2-channel OME-Zarr
// 0.4 group of 2 levels (zarr-python) and a sharded Zarr v3 array (zarr_v3_fixture.hpp: zarr 2.13
// writes no v3): `render` of the input gives the bits of rendering its converted .scv (at the
// default, full budget), and `info` agrees with the .scv's info field by field where both have
// the field. `export` of an input converts it first and leaves nothing behind; an unknown format,
// an input over --budget and `stream` of a non-.scv are one line each.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "core/image.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"
#include "zarr_v3_fixture.hpp"

namespace fs = std::filesystem;
using sparsecast::test_support::CommandResult;
using sparsecast::test_support::slurp;

namespace {

// v.raw: the volume (z, y, x; x fastest) every single-channel fixture holds: a ball of random
// values in zeros (empty bricks), 56x40x24 (no axis a whole number of bricks).
const char* kFixtures = R"PY(
import os, sys, gzip
import numpy as np, nibabel as nib, tifffile, zarr
out = sys.argv[1]
rng = np.random.default_rng(29)
Z, Y, X = 24, 40, 56
zz, yy, xx = np.mgrid[0:Z, 0:Y, 0:X]
ball = (zz - 12) ** 2 + ((yy - 20) / 1.5) ** 2 + (xx - 30) ** 2 < 130
d = np.where(ball, rng.integers(100, 1000, (Z, Y, X)), 0).astype(np.uint16)
d.tofile(os.path.join(out, "v.raw"))
p = lambda name: os.path.join(out, name)
img = nib.Nifti1Image(np.asfortranarray(d.transpose(2, 1, 0)), np.diag([0.5, 0.5, 2.0, 1.0]))
img.header.set_xyzt_units("mm")
nib.save(img, p("v.nii.gz"))
tifffile.imwrite(p("stack.tif"), d, photometric="minisblack")
two = np.stack([d, (d // 3 + 7 * ball).astype(np.uint16)])
tifffile.imwrite(p("two.ome.tif"), two, ome=True, photometric="minisblack",
                 metadata={"axes": "CZYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5, "PhysicalSizeZ": 1.5,
                           "Channel": {"Name": ["dapi", "gfp"]}})
with open(p("v.nrrd"), "wb") as f:
    f.write(b"NRRD0004\ntype: uint16\ndimension: 3\nsizes: %d %d %d\nspacings: 1 1 1.5\n"
            b"encoding: raw\nendian: little\n\n" % (X, Y, Z))
    f.write(d.tobytes())
z = zarr.open(p("v2.zarr"), mode="w", shape=d.shape, chunks=(8, 16, 32), dtype=d.dtype)
z[...] = d
g = zarr.open_group(p("two.ome.zarr"), mode="w")
g.create_dataset("0", data=two, chunks=(1, 8, 16, 32))
g.create_dataset("1", data=two[:, ::2, ::2, ::2], chunks=(1, 8, 16, 32))
g.attrs["multiscales"] = [{"version": "0.4", "name": "two",
    "axes": [{"name": "c", "type": "channel"}] + [{"name": a, "type": "space", "unit": "micrometer"} for a in "zyx"],
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 2.0, 0.5, 0.5]}]},
                 {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [1, 4.0, 1.0, 1.0]}]}]}]
g.attrs["omero"] = {"channels": [
    {"label": "nuclei", "color": "0000FF", "window": {"start": 100, "end": 900, "min": 0, "max": 1000}, "active": True},
    {"label": "membrane", "color": "00FF00", "window": {"start": 50, "end": 300, "min": 0, "max": 1000}, "active": True}]}
)PY";

class InputsFixture : public sparsecast::test_support::PythonFixtureSuite<InputsFixture> {
 protected:
  static void SetUpTestSuite() {
    if (!write_fixtures(kFixtures, {"numpy", "nibabel", "tifffile", "zarr"})) return;
    // The sharded v3 array, from the same voxels: shards of 16x32x32 holding 8x16x16 chunks, zstd.
    const std::string raw = slurp(at("v.raw"));
    sparsecast::test_support::V3Spec s;
    s.shape = {24, 40, 56}, s.chunk = {16, 32, 32}, s.inner = {8, 16, 16};
    s.codec.kind = sparsecast::zarr::Compressor::Zstd;
    s.codec.level = 3;
    sparsecast::test_support::write_v3_array(at("v3.zarr"), s, std::vector<uint8_t>(raw.begin(), raw.end()));
  }
  static CommandResult run(const std::string& args) {
    return sparsecast::test_support::run_sparsecast(args, dir_->path());
  }
  // Exit 1, one line on stderr holding every one of `words`.
  static void expect_one_line(const std::string& args, const std::vector<std::string>& words) {
    const CommandResult r = run(args);
    EXPECT_EQ(r.exit_code, 1) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
    for (const auto& w : words) EXPECT_NE(r.err.find(w), std::string::npos) << "'" << w << "' in: " << r.err;
  }
};

class InputsCli : public InputsFixture, public ::testing::WithParamInterface<std::string> {};

// Every field of `input`'s info (but its path and what only an input has) is the .scv's; levels
// and metadata: each of their fields that the input's info has.
void expect_info_agrees(const nlohmann::json& input, const nlohmann::json& scv) {
  for (const char* key : {"dims", "type", "spacing", "origin", "brick_shape", "value_range", "channels", "levels",
                          "bricks_total", "bytes_uncompressed"})
    EXPECT_TRUE(input.contains(key) && !input[key].is_null()) << key << " missing from " << input.dump();
  for (const auto& [key, value] : input.items()) {
    if (key == "path" || key == "input_bytes" || key == "in_place_index") continue;
    ASSERT_TRUE(scv.contains(key)) << key;
    if (key == "levels") {
      ASSERT_EQ(value.size(), scv[key].size());
      for (size_t l = 0; l < value.size(); ++l)
        for (const auto& [k, v] : value[l].items()) EXPECT_EQ(v, scv[key][l][k]) << "level " << l << " " << k;
    } else if (key == "metadata") {
      for (const auto& [k, v] : value.items()) EXPECT_EQ(v, scv[key][k]) << "metadata " << k;
    } else {
      EXPECT_EQ(value, scv[key]) << key;
    }
  }
}

TEST_P(InputsCli, RendersTheBitsOfItsConvertedBrickFileAndInfoAgrees) {
  const std::string input = at(GetParam()), scv = at(GetParam() + ".scv");
  CommandResult r = run("convert " + input + " -o " + scv);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run("render " + input + " --size 48x40 -o " + at("input.png"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run("render " + scv + " --size 48x40 -o " + at("scv.png"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string a = slurp(at("input.png")), b = slurp(at("scv.png"));
  EXPECT_FALSE(a.empty());
  EXPECT_TRUE(a == b) << GetParam() << ": the render differs from its converted brick file's";
  unsigned w = 0, h = 0;
  const auto px = sparsecast::read_png_rgba8(at("input.png"), w, h);
  EXPECT_GT(std::count_if(px.begin(), px.end(), [](uint8_t v) { return v > 10; }), 200) << "nothing drawn";

  r = run("info --json " + input);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json ji = nlohmann::json::parse(r.out);
  r = run("info --json " + scv);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_info_agrees(ji, nlohmann::json::parse(r.out));
  // The text's first line (dims, type, spacing, values) is the .scv's but for the path.
  const CommandResult ti = run("info " + input), ts = run("info " + scv);
  ASSERT_EQ(ti.exit_code, 0) << ti.err;
  const std::string li = ti.out.substr(input.size(), ti.out.find('\n') - input.size());
  const std::string ls = ts.out.substr(scv.size(), ts.out.find('\n') - scv.size());
  EXPECT_EQ(li, ls);
}

INSTANTIATE_TEST_SUITE_P(Formats, InputsCli,
                         ::testing::Values("v.nii.gz", "stack.tif", "two.ome.tif", "v.nrrd", "v2.zarr", "v3.zarr",
                                           "two.ome.zarr"),
                         [](const ::testing::TestParamInfo<std::string>& p) {
                           std::string n = p.param;
                           std::replace(n.begin(), n.end(), '.', '_');
                           return n;
                         });

// Several channels come through as a brick file's: named, coloured and windowed by the file.
TEST_F(InputsFixture, ChannelsOfAnOmeZarrAreTheFilesNamesColoursAndWindows) {
  const CommandResult r = run("info --json " + at("two.ome.zarr"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json ch = nlohmann::json::parse(r.out)["channels"];
  ASSERT_EQ(ch.size(), 2u);
  EXPECT_EQ(ch[0]["name"], "nuclei");
  EXPECT_EQ(ch[1]["color"], nlohmann::json::parse("[0.0, 1.0, 0.0]"));
  EXPECT_EQ(ch[1]["window"], nlohmann::json::parse("[50.0, 300.0]"));
}

// export of an input: the voxels of the export of its converted .scv, no scratch folder left.
TEST_F(InputsFixture, ExportOfAnInputConvertsItFirstAndLeavesNothingBehind) {
  ASSERT_EQ(run("export " + at("v.nii.gz") + " -o " + at("nii.raw")).exit_code, 0);
  EXPECT_TRUE(slurp(at("nii.raw")) == slurp(at("v.raw"))) << "the export is not the NIfTI's voxels";
  const CommandResult r = run("export " + at("two.ome.tif") + " -o " + at("two.zarr"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(at("two.zarr/0/.zarray")));
  for (const auto& e : fs::directory_iterator(dir_->path()))
    EXPECT_EQ(e.path().filename().string().find(".convert"), std::string::npos) << "left behind: " << e.path();
  // An input that cannot be read: its one line, and nothing written.
  expect_one_line("export " + at("v.raw") + " -o " + at("bad.raw"), {"not a volume sparsecast recognises"});
  EXPECT_FALSE(fs::exists(at("bad.raw")));
}

TEST_F(InputsFixture, UnknownFormatsTooLargeInputsAndStreamAreOneLine) {
  std::ofstream(at("notes.txt")) << "not a volume\n";
  std::vector<std::string> commands = {"render", "info", "bench", "export -o " + at("n.raw")};
#ifdef SPARSECAST_HAVE_VIEWER
  commands.push_back("view");
#endif
  for (const std::string& command : commands)
    expect_one_line(command + " " + at("notes.txt"),
                    {"not a volume sparsecast recognises", "NIfTI", "TIFF", "NRRD", "Zarr", "OpenVDB", "--dims"});
  expect_one_line("render " + at("v.nii.gz") + " --budget 64K -o " + at("x.png"),
                  {"v.nii.gz", "105 KiB", "--budget", "sparsecast convert " + at("v.nii.gz") + " -o " + at("v.scv")});
  EXPECT_FALSE(fs::exists(at("x.png")));
  expect_one_line("render " + at("v.nrrd") + " --residency sparse -o " + at("x.png"),
                  {"--residency sparse needs a brick file", "sparsecast convert " + at("v.nrrd") + " -o " + at("v.scv")});
  expect_one_line("stream " + at("two.ome.zarr"),
                  {"streaming in place reads one", "sparsecast convert " + at("two.ome.zarr")});
}

}  // namespace
