// Multi-channel volumes end to end (issue 28): a 3-channel OME-Zarr written by zarr-python with
// omero colours and windows, a 3-channel OME-TIFF written by tifffile (CZYX, channel names and
// colours), NIfTI vector data written by nibabel and several inputs to one convert, each kept
// channel by channel; `info --json` lists the file's names, colours and windows; `export --format
// ome-zarr` (0.4 read back by zarr-python, 0.5 by the converter) keeps every channel and the omero
// metadata; and every bad input fails in one line.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "io/scv_reader.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;
using sparsecast::test_support::slurp;

namespace {

// The fixtures: channel c of every 3-channel volume is saved as c<c>.raw (z, y, x; x fastest),
// uint16 (OME-Zarr, OME-TIFF) and float32 (NIfTI). Channel ranges differ (channel 1 is offset by
// 1000) so that a channel read in another's place cannot pass.
const char* kFixtures = R"PY(
import os, sys
import numpy as np, zarr, tifffile, nibabel as nib
out = sys.argv[1]
rng = np.random.default_rng(28)
Z, Y, X = 21, 35, 70
d = rng.integers(0, 200, (3, Z, Y, X)).astype(np.uint16)
d[1] += 1000
d[2] //= 3
d[2, :, :, 40:] = 0   # empty bricks in one channel only
for c in range(3):
    d[c].tofile(os.path.join(out, "c%d.raw" % c))
# OME-Zarr 0.4 with omero channels.
g = zarr.open_group(os.path.join(out, "three.ome.zarr"), mode="w")
g.create_dataset("0", data=d, chunks=(1, 8, 16, 32))
g.attrs["multiscales"] = [{"version": "0.4", "name": "three",
    "axes": [{"name": "c", "type": "channel"}] + [{"name": a, "type": "space", "unit": "micrometer"} for a in "zyx"],
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 2.0, 0.5, 0.5]}]}]}]
g.attrs["omero"] = {"channels": [
    {"label": "nuclei", "color": "0000FF", "window": {"start": 10, "end": 150, "min": 0, "max": 255}, "active": True},
    {"label": "membrane", "color": "00FF00", "window": {"start": 1000, "end": 1100, "min": 0, "max": 2000}, "active": False},
    {"label": "marker", "color": "FF00FF", "window": {"start": 0, "end": 60, "min": 0, "max": 100}, "active": True}]}
# OME-TIFF, CZYX, channel names and OME colours (signed RGBA: red, green; the third has none).
tifffile.imwrite(os.path.join(out, "three.ome.tif"), d, ome=True, photometric="minisblack",
                 metadata={"axes": "CZYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5, "PhysicalSizeZ": 2.0,
                           "Channel": {"Name": ["dapi", "gfp", "rfp"]}})
tifffile.imwrite(os.path.join(out, "coloured.ome.tif"), d, ome=True, photometric="minisblack",
                 metadata={"axes": "CZYX", "Channel": {"Name": ["r", "g", "w"], "Color": [-16776961, 16711935, -1]}})
# NIfTI vector data: x, y, z, t = 1, 3 components (float32).
f = (d.astype(np.float32) * 0.5).transpose(3, 2, 1, 0)[:, :, :, np.newaxis, :]
img = nib.Nifti1Image(np.asfortranarray(f), np.eye(4))
img.header.set_intent("vector")
nib.save(img, os.path.join(out, "vec.nii"))
for c in range(3):
    (d[c].astype(np.float32) * 0.5).tofile(os.path.join(out, "v%d.raw" % c))
# One file per channel, and files that do not match them.
for c, name in enumerate(["nuclei", "membrane", "marker"]):
    d[c].tofile(os.path.join(out, "%s_70x35x21_uint16.raw" % name))
d[0, :20].tofile(os.path.join(out, "short_70x35x20_uint16.raw"))
d[0].astype(np.uint8).tofile(os.path.join(out, "bytes_70x35x21_uint8.raw"))
# 8-bit channels of whole 64x32x32 bricks (the export's one-brick-chunk path).
b = rng.integers(0, 255, (3, 40, 40, 70)).astype(np.uint8)
for c in range(3):
    b[c].tofile(os.path.join(out, "b%d_70x40x40_uint8.raw" % c))
np.save(os.path.join(out, "b.npy"), b)
# 65 channels.
z = zarr.open_group(os.path.join(out, "many.ome.zarr"), mode="w")
z.create_dataset("0", data=np.zeros((65, 2, 3, 4), np.uint8), chunks=(65, 2, 3, 4))
z.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": "c", "type": "channel"}] +
    [{"name": a, "type": "space"} for a in "zyx"],
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1, 1]}]}]}]
)PY";

using Result = sparsecast::test_support::CommandResult;

class ChannelFilesCli : public sparsecast::test_support::PythonFixtureSuite<ChannelFilesCli> {
 protected:
  static void SetUpTestSuite() { write_fixtures(kFixtures, {"numpy", "zarr", "tifffile", "nibabel"}); }
  Result run(const std::string& args) {
    return sparsecast::test_support::run_shell(std::string(SPARSECAST_EXE) + " " + args, dir_->path());
  }
  void convert(const std::string& inputs, const std::string& scv, const std::string& options = "") {
    const Result r = run("convert " + inputs + " -o " + at(scv) + " --force " + options);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  nlohmann::json info(const std::string& scv) {
    const Result r = run("info --json " + at(scv));
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(r.out);
  }
  // Channel c of `scv` at level 0, read through ScvReader, equals `raw` (the input's channel).
  void expect_channels(const std::string& scv, const std::vector<std::string>& raws) {
    const sparsecast::ScvReader r(at(scv));
    ASSERT_EQ(r.channel_count(), raws.size());
    for (uint32_t c = 0; c < raws.size(); ++c) {
      const std::string want = slurp(at(raws[c]));
      const auto got = r.read_level(0, c).data;
      ASSERT_EQ(got.size(), want.size()) << scv << " channel " << c;
      EXPECT_TRUE(std::equal(got.begin(), got.end(), reinterpret_cast<const uint8_t*>(want.data())))
          << scv << " channel " << c << " differs from " << raws[c];
    }
  }
  // Exit 1 or 2, one line on stderr holding every one of `words`, no output file.
  void expect_clean_failure(const std::string& args, const std::vector<std::string>& words) {
    const std::string out = at("bad.scv");
    fs::remove(out);
    const Result r = run("convert " + args + " -o " + out);
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    for (const auto& w : words) EXPECT_NE(r.err.find(w), std::string::npos) << "'" << w << "' in: " << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out)) << args;
  }

};

const std::vector<std::string> kRaws = {"c0.raw", "c1.raw", "c2.raw"};

TEST_F(ChannelFilesCli, OmeZarrKeepsEveryChannelWithItsOmeroNamesColoursAndWindows) {
  convert(at("three.ome.zarr"), "zarr.scv");
  expect_channels("zarr.scv", kRaws);
  const nlohmann::json j = info("zarr.scv");
  const nlohmann::json want = nlohmann::json::parse(R"([
    {"name": "nuclei", "color": [0.0, 0.0, 1.0], "window": [10.0, 150.0], "visible": true},
    {"name": "membrane", "color": [0.0, 1.0, 0.0], "window": [1000.0, 1100.0], "visible": false},
    {"name": "marker", "color": [1.0, 0.0, 1.0], "window": [0.0, 60.0], "visible": true}])");
  ASSERT_EQ(j["channels"].size(), 3u) << j.dump();
  for (size_t c = 0; c < 3; ++c)
    for (const char* key : {"name", "color", "window", "visible"})
      EXPECT_EQ(j["channels"][c][key], want[c][key]) << c << " " << key;
  // Each channel's range is its own; the header's spans all three.
  EXPECT_EQ(j["channels"][1]["range"][0].get<double>(), 1000.0);
  EXPECT_LT(j["channels"][2]["range"][1].get<double>(), 67.0);
  EXPECT_EQ(j["value_range"][1], j["channels"][1]["range"][1]);
  EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 0.5, 2.0}));
  // Bricks over all channels: channel 2's right half is empty.
  EXPECT_GT(j["bricks_empty"].get<uint64_t>(), 0u);
  EXPECT_EQ(j["bricks_total"].get<uint64_t>() % 3, 0u);
  const Result text = run("info " + at("zarr.scv"));
  EXPECT_NE(text.out.find("3 channels:"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("1 membrane: color 0,1,0, window [1000, 1100]"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("(hidden)"), std::string::npos) << text.out;
  // --channel keeps one channel, and what the file says about it.
  convert(at("three.ome.zarr"), "one.scv", "--channel 1");
  expect_channels("one.scv", {"c1.raw"});
  const nlohmann::json one = info("one.scv");
  ASSERT_EQ(one["channels"].size(), 1u);
  EXPECT_EQ(one["channels"][0]["name"], "membrane");
  EXPECT_EQ(one["channels"][0]["window"], nlohmann::json({1000.0, 1100.0}));
}

TEST_F(ChannelFilesCli, OmeTiffFromTifffileKeepsEveryChannelWithItsNamesAndColours) {
  convert(at("three.ome.tif"), "tif.scv");
  expect_channels("tif.scv", kRaws);
  nlohmann::json j = info("tif.scv");
  ASSERT_EQ(j["channels"].size(), 3u);
  EXPECT_EQ(j["channels"][0]["name"], "dapi");
  EXPECT_EQ(j["channels"][1]["name"], "gfp");
  EXPECT_EQ(j["channels"][2]["name"], "rfp");
  // No colours or windows in the file: the default palette for three, each channel's range.
  EXPECT_EQ(j["channels"][0]["color"], nlohmann::json({0.0, 1.0, 1.0}));
  EXPECT_EQ(j["channels"][1]["color"], nlohmann::json({1.0, 1.0, 0.0}));
  EXPECT_EQ(j["channels"][1]["window"], j["channels"][1]["range"]);
  EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 0.5, 2.0}));
  EXPECT_NE(j["metadata"]["source"].get<std::string>().find("3 channels"), std::string::npos);
  // OME Color is a signed 32-bit RGBA integer.
  convert(at("coloured.ome.tif"), "coloured.scv");
  j = info("coloured.scv");
  EXPECT_EQ(j["channels"][0]["color"], nlohmann::json({1.0, 0.0, 0.0}));
  EXPECT_EQ(j["channels"][1]["color"], nlohmann::json({0.0, 1.0, 0.0}));
  EXPECT_EQ(j["channels"][2]["color"], nlohmann::json({1.0, 1.0, 1.0}));
}

TEST_F(ChannelFilesCli, NiftiVectorComponentsAreChannels) {
  convert(at("vec.nii"), "vec.scv");
  expect_channels("vec.scv", {"v0.raw", "v1.raw", "v2.raw"});
  convert(at("vec.nii"), "vec1.scv", "--channel 2");
  expect_channels("vec1.scv", {"v2.raw"});
  expect_clean_failure(at("vec.nii") + " --channel 3", {"--channel 3 does not exist", "3 vector components"});
}

TEST_F(ChannelFilesCli, SeveralInputsAreChannelsNamedAfterTheirFiles) {
  convert(at("nuclei_70x35x21_uint16.raw") + " " + at("membrane_70x35x21_uint16.raw") + " " +
              at("marker_70x35x21_uint16.raw"),
          "inputs.scv");
  expect_channels("inputs.scv", kRaws);
  const nlohmann::json j = info("inputs.scv");
  ASSERT_EQ(j["channels"].size(), 3u);
  EXPECT_EQ(j["channels"][0]["name"], "nuclei_70x35x21_uint16");
  EXPECT_EQ(j["channels"][2]["name"], "marker_70x35x21_uint16");
  EXPECT_NE(j["metadata"]["source"].get<std::string>().find("3 inputs as channels"), std::string::npos);
}

TEST_F(ChannelFilesCli, ExportOmeZarrKeepsEveryChannelAndTheOmeroMetadata) {
  convert(at("three.ome.zarr"), "e.scv");
  // NGFF 0.4, read back by zarr-python: every channel equal, c first, omero as the file said.
  Result r = run("export " + at("e.scv") + " -o " + at("e04.zarr") + " --force");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_TRUE(sparsecast::test_support::run_python(R"PY(
import sys, os, numpy as np, zarr
out, store = sys.argv[1], sys.argv[2]
g = zarr.open_group(store, mode="r")
a = g["0"]
assert a.shape == (3, 21, 35, 70), a.shape
assert a.chunks[0] == 1, a.chunks
for c in range(3):
    want = np.fromfile(os.path.join(out, "c%d.raw" % c), np.uint16).reshape(21, 35, 70)
    assert (a[c] == want).all(), "channel %d differs" % c
ms = g.attrs["multiscales"][0]
assert [x["name"] for x in ms["axes"]] == ["c", "z", "y", "x"], ms["axes"]
assert ms["axes"][0]["type"] == "channel"
ch = g.attrs["omero"]["channels"]
assert [x["label"] for x in ch] == ["nuclei", "membrane", "marker"], ch
assert [x["color"] for x in ch] == ["0000FF", "00FF00", "FF00FF"], ch
assert [x["active"] for x in ch] == [True, False, True], ch
assert (ch[0]["window"]["start"], ch[0]["window"]["end"]) == (10, 150), ch[0]
assert ch[1]["window"]["min"] == 1000 and ch[1]["window"]["start"] == 1000, ch[1]
lv1 = g["1"]
assert lv1.shape == (3, 11, 18, 35), lv1.shape
)PY",
                                                   {dir_->path().string(), at("e04.zarr")}));
  // NGFF 0.5 (zarr-python 2 reads no v3): its metadata, then converted back channel for channel.
  r = run("export " + at("e.scv") + " -o " + at("e05.zarr") + " --zarr-version 3 --force");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto group = nlohmann::json::parse(slurp(at("e05.zarr/zarr.json")));
  EXPECT_EQ(group["attributes"]["ome"]["omero"]["channels"][1]["label"], "membrane");
  EXPECT_EQ(group["attributes"]["ome"]["multiscales"][0]["axes"][0]["name"], "c");
  const auto array = nlohmann::json::parse(slurp(at("e05.zarr/0/zarr.json")));
  EXPECT_EQ(array["shape"], nlohmann::json({3, 21, 35, 70}));
  EXPECT_EQ(array["dimension_names"], nlohmann::json({"c", "z", "y", "x"}));
  convert(at("e05.zarr"), "back05.scv");
  expect_channels("back05.scv", kRaws);
  const nlohmann::json j = info("back05.scv");
  EXPECT_EQ(j["channels"][2]["name"], "marker");
  EXPECT_EQ(j["channels"][1]["visible"], false);
  EXPECT_EQ(j["channels"][0]["window"], nlohmann::json({10.0, 150.0}));
  // Chunks that are whole bricks (read without a copy) come from their own channel too, in 0.4
  // and 0.5 (converted back).
  convert(at("b0_70x40x40_uint8.raw") + " " + at("b1_70x40x40_uint8.raw") + " " + at("b2_70x40x40_uint8.raw"), "b.scv");
  ASSERT_EQ(run("export " + at("b.scv") + " -o " + at("b04.zarr") + " --force").exit_code, 0);
  ASSERT_TRUE(sparsecast::test_support::run_python(R"PY(
import sys, numpy as np, zarr
b = np.load(sys.argv[1])
a = zarr.open_group(sys.argv[2], mode="r")["0"]
for c in range(3):
    assert (a[c] == b[c]).all(), "channel %d differs" % c
)PY",
                                                   {at("b.npy"), at("b04.zarr")}));
  ASSERT_EQ(run("export " + at("b.scv") + " -o " + at("b05.zarr") + " --zarr-version 3 --force").exit_code, 0);
  convert(at("b05.zarr"), "b05.scv");
  expect_channels("b05.scv", {"b0_70x40x40_uint8.raw", "b1_70x40x40_uint8.raw", "b2_70x40x40_uint8.raw"});
  // A raw export holds the channels one after another (numpy's C, Z, Y, X).
  r = run("export " + at("e.scv") + " -o " + at("all.raw") + " --force");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(slurp(at("all.raw")), slurp(at("c0.raw")) + slurp(at("c1.raw")) + slurp(at("c2.raw")));
}

TEST_F(ChannelFilesCli, BadChannelInputsFailInOneLine) {
  const std::string a = at("nuclei_70x35x21_uint16.raw");
  expect_clean_failure(a + " " + at("short_70x35x20_uint16.raw"),
                       {"short_70x35x20_uint16.raw' is 70x35x20 uint16 but '" + a + "' is 70x35x21 uint16",
                        "same dimensions"});
  expect_clean_failure(a + " " + at("bytes_70x35x21_uint8.raw"), {"is 70x35x21 uint8 but", "same voxel type"});
  std::string many;
  for (int i = 0; i < 65; ++i) many += " " + a;
  expect_clean_failure(many, {"65 inputs", "at most 64 channels"});
  expect_clean_failure(at("many.ome.zarr"), {"65 channels", "at most 64", "--channel N"});
  expect_clean_failure(at("three.ome.tif") + " --channel 3", {"--channel 3 does not exist", "3 channels"});
  expect_clean_failure(at("three.ome.zarr") + " --channel 7", {"--channel 7 does not exist", "3 channels"});
  expect_clean_failure(a + " " + a + " --channel 0", {"--channel picks a channel of one input"});
  expect_clean_failure(at("three.ome.tif") + " " + a, {"three.ome.tif' has 3 channels", "each of several inputs"});
  // No input at all: refused by the command line (exit 2 or 1), one line.
  const Result none = run("convert -o " + at("bad.scv"));
  EXPECT_TRUE(none.exit_code == 1 || none.exit_code == 2) << none.err;
  EXPECT_FALSE(fs::exists(at("bad.scv")));
  // --channel of a single-channel 5D NIfTI-less input.
  expect_clean_failure(a + " --channel 0", {"--channel"});
}

}  // namespace
