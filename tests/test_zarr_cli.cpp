// OME-Zarr / Zarr input end to end: v2 arrays and OME-Zarr 0.4 groups written by zarr-python
// (2.13), converted with `sparsecast convert`, exported back to raw and compared byte for byte with
// the numpy arrays; the spacing and origin in `info --json`; and broken arrays, each one clean
// line naming the file and chunk, a non-zero exit and no output left behind.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"
#include "zarr_v3_fixture.hpp"

namespace fs = std::filesystem;

namespace {

// The fixtures: each array NAME beside NAME.raw, the numpy array as C-order little-endian bytes
// ((z, y, x) C order is x fastest, as sparsecast's raw files).
const char* kFixtures = R"PY(
import sys, os, json
import numpy as np, zarr
from numcodecs import Blosc, Zstd, Zlib, GZip
out = sys.argv[1]
rng = np.random.default_rng(5)
def save(name, arr):
    a = np.asarray(arr); a = a.astype(a.dtype.newbyteorder("<"))
    open(os.path.join(out, name + ".raw"), "wb").write(a.tobytes(order="C"))
def arr(name, data, chunks, **kw):
    z = zarr.open(os.path.join(out, name), mode="w", shape=data.shape, chunks=chunks, dtype=data.dtype, **kw)
    z[...] = data
    save(name, z[...])
    return z
arr("blosc", rng.integers(0, 65535, (37, 45, 51), dtype=np.uint16), (16, 20, 17),
    compressor=Blosc(cname="zstd", clevel=3, shuffle=Blosc.SHUFFLE))
arr("zstd", rng.integers(-30000, 30000, (20, 33, 30), dtype=np.int16), (7, 8, 9), compressor=Zstd(level=3))
arr("forder", rng.integers(0, 255, (19, 23, 29), dtype=np.uint8), (8, 9, 10), order="F",
    compressor=Blosc(cname="lz4", clevel=5, shuffle=Blosc.NOSHUFFLE))
arr("zlib", rng.standard_normal((11, 13, 17)).astype(np.float32), (5, 13, 6), compressor=Zlib(level=6))
arr("slash", rng.integers(0, 65535, (12, 14, 16), dtype=np.uint16).astype(">u2"), (5, 5, 5), compressor=GZip(level=5),
    dimension_separator="/")
z = zarr.open(os.path.join(out, "missing"), mode="w", shape=(10, 12, 14), chunks=(4, 5, 6), dtype=np.uint16,
              fill_value=7, compressor=Zstd(level=1))
z[0:4, :, :] = rng.integers(100, 200, (4, 12, 14), dtype=np.uint16)
os.remove(os.path.join(out, "missing", "0.1.1"))
save("missing", z[...])
# OME-Zarr 0.4: two levels, dataset and multiscale transforms.
g = zarr.open_group(os.path.join(out, "ome.zarr"), mode="w")
l0 = rng.integers(0, 255, (16, 24, 32), dtype=np.uint8)
g.create_dataset("0", data=l0, chunks=(8, 8, 8), compressor=Blosc())
g.create_dataset("1", data=l0[::2, ::2, ::2], chunks=(8, 8, 8), compressor=Blosc())
save("ome0", l0); save("ome1", l0[::2, ::2, ::2])
axes = [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
g.attrs["multiscales"] = [{"version": "0.4", "name": "test", "axes": axes,
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.0, 0.25, 0.125]},
                                                              {"type": "translation", "translation": [5.0, 10.0, 15.0]}]},
                 {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [2.0, 0.5, 0.25]},
                                                              {"type": "translation", "translation": [5.5, 10.125, 15.0625]}]}],
    "coordinateTransformations": [{"type": "scale", "scale": [2.0, 2.0, 2.0]}]}]
# 5D tczyx.
g5 = zarr.open_group(os.path.join(out, "tczyx.zarr"), mode="w")
d5 = rng.integers(0, 65535, (3, 2, 5, 6, 7), dtype=np.uint16)
g5.create_dataset("0", data=d5, chunks=(1, 1, 3, 4, 5), compressor=Zstd())
save("tczyx_t2_c1", d5[2, 1])
save("tczyx_t2", d5[2])
g5.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": "t", "type": "time", "unit": "second"},
    {"name": "c", "type": "channel"}] + axes,
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 3.0, 1.5, 1.5]}]}]}]
# Plain uncompressed array for the hostile cases.
arr("plain", rng.integers(0, 65535, (6, 7, 8), dtype=np.uint16), (3, 4, 5), compressor=None)
)PY";

using sparsecast::test_support::slurp;
using Result = sparsecast::test_support::CommandResult;

class ZarrCli : public sparsecast::test_support::PythonFixtureSuite<ZarrCli> {
 protected:
  static void SetUpTestSuite() { write_fixtures(kFixtures, {"zarr", "numcodecs", "numpy"}); }
  Result run(const std::string& args) {
    return sparsecast::test_support::run_shell(std::string(SPARSECAST_EXE) + " " + args, dir_->path());
  }
  // convert INPUT (with `options`), export level 0, compare with NAME.raw.
  void expect_round_trip(const std::string& input, const std::string& raw, const std::string& options = "") {
    const std::string scv = at(raw + ".scv"), back = at(raw + ".back.raw");
    const Result c = run("convert " + at(input) + " -o " + scv + " --force " + options);
    ASSERT_EQ(c.exit_code, 0) << c.err;
    const Result e = run("export " + scv + " -o " + back + " --force");
    ASSERT_EQ(e.exit_code, 0) << e.err;
    const std::string want = slurp(at(raw + ".raw")), got = slurp(back);
    ASSERT_FALSE(want.empty());
    EXPECT_EQ(got.size(), want.size()) << input;
    EXPECT_TRUE(got == want) << input << ": the exported voxels differ from the numpy array";
  }
  nlohmann::json info(const std::string& scv) {
    const Result r = run("info --json " + scv);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(r.out);
  }
  // A copy of fixture `name` to break.
  std::string copy(const std::string& name, const std::string& as) {
    fs::remove_all(at(as));
    fs::copy(at(name), at(as), fs::copy_options::recursive);
    return at(as);
  }
  // Exit 1 or 2, one line on stderr containing every one of `words`, no output file.
  void expect_clean_failure(const std::string& input, const std::vector<std::string>& words) {
    const std::string out = at("hostile.scv");
    fs::remove(out);
    const Result r = run("convert " + input + " -o " + out);
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << input << " -> " << r.exit_code << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    for (const auto& w : words) EXPECT_NE(r.err.find(w), std::string::npos) << "'" << w << "' in: " << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out)) << input;
  }
  static void write_text(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

};

TEST_F(ZarrCli, V2ArraysRoundTripByteForByte) {
  for (const char* name : {"blosc", "zstd", "forder", "zlib", "slash", "missing"}) {
    SCOPED_TRACE(name);
    expect_round_trip(name, name);
  }
  // The missing chunk really is missing, and the fill value (7) is in the numpy array there.
  EXPECT_FALSE(fs::exists(at("missing/0.1.1")));
  const std::string want = slurp(at("missing.raw"));
  uint16_t v = 0;
  std::memcpy(&v, want.data() + 2 * ((4 * 12 + 5) * 14 + 6), 2);
  EXPECT_EQ(v, 7);
  EXPECT_EQ(info(at("zlib.scv"))["type"], "float32");
}

TEST_F(ZarrCli, OmeZarr04SpacingOriginAndLevels) {
  expect_round_trip("ome.zarr", "ome0");
  nlohmann::json j = info(at("ome0.scv"));
  EXPECT_EQ(j["dims"], nlohmann::json({32, 24, 16}));
  // Dataset scale x multiscale scale: z 1 * 2, y 0.25 * 2, x 0.125 * 2; the translations scaled
  // by the multiscale's scale are voxel centres: the origin is half a voxel before them.
  EXPECT_EQ(j["spacing"], nlohmann::json({0.25, 0.5, 2.0}));
  EXPECT_EQ(j["origin"], nlohmann::json({30.0 - 0.125, 20.0 - 0.25, 10.0 - 1.0}));
  EXPECT_EQ(j["metadata"]["source_metadata"]["units"]["x"], "micrometer");
  EXPECT_EQ(j["metadata"]["source_metadata"]["dataset_path"], "0");
  EXPECT_EQ(j["metadata"]["source_metadata"]["dtype"], "|u1");
  const Result text = run("info " + at("ome0.scv"));
  EXPECT_NE(text.out.find("source: spacing in micrometer"), std::string::npos) << text.out;

  expect_round_trip("ome.zarr", "ome1", "--level 1");
  j = info(at("ome1.scv"));
  EXPECT_EQ(j["dims"], nlohmann::json({16, 12, 8}));
  EXPECT_EQ(j["spacing"], nlohmann::json({0.5, 1.0, 4.0}));
  EXPECT_EQ(j["origin"], nlohmann::json({30.125 - 0.25, 20.25 - 0.5, 11.0 - 2.0}));
  // The level's array directly: the same voxels and, from its group, the same transforms.
  expect_round_trip("ome.zarr/1", "ome1");
  EXPECT_EQ(info(at("ome1.scv"))["spacing"], nlohmann::json({0.5, 1.0, 4.0}));
  expect_clean_failure(at("ome.zarr") + " --level 2", {"--level 2 does not exist", "2 levels"});
}

TEST_F(ZarrCli, FiveDimensionalChannelAndTimepoint) {
  expect_round_trip("tczyx.zarr", "tczyx_t2_c1", "--channel 1 --timepoint 2");
  EXPECT_EQ(info(at("tczyx_t2_c1.scv"))["spacing"], nlohmann::json({1.5, 1.5, 3.0}));
  // Without --channel: both channels, exported channel after channel as numpy's d5[2] is stored.
  expect_round_trip("tczyx.zarr", "tczyx_t2", "--timepoint 2");
  EXPECT_EQ(info(at("tczyx_t2.scv"))["channels"].size(), 2u);
  expect_clean_failure(at("tczyx.zarr") + " --channel 2", {"--channel 2 does not exist", "2 channels"});
  expect_clean_failure(at("tczyx.zarr") + " --channel 0 --timepoint 3", {"--timepoint 3 does not exist"});
  // --level is for OME-Zarr only.
  expect_clean_failure(at("plain.raw") + " --dims 8x7x6 --type uint16 --level 1", {"--level", "is not Zarr"});
}

TEST_F(ZarrCli, HostileArrays) {
  // A truncated chunk.
  std::string d = copy("zstd", "h_truncated");
  fs::resize_file(d + "/1.2.0", fs::file_size(d + "/1.2.0") / 2);
  expect_clean_failure(d, {"h_truncated/1.2.0", "chunk 1.2.0"});
  // A blosc chunk whose header lies about its compressed size.
  d = copy("blosc", "h_blosc");
  {
    std::fstream f(d + "/0.1.2", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(12);
    f.write("\xff\xff\xff\x7f", 4);
  }
  expect_clean_failure(d, {"h_blosc/0.1.2", "blosc"});
  // An uncompressed chunk of the wrong size.
  d = copy("plain", "h_size");
  { std::ofstream(d + "/1.0.1", std::ios::app | std::ios::binary) << "xx"; }
  expect_clean_failure(d, {"h_size/1.0.1", "not the chunk's 120"});
  // Metadata edits of the uncompressed array.
  const std::string zarray = slurp(at("plain/.zarray"));
  const auto edit = [&](const std::string& as, const std::string& from, const std::string& to) {
    const std::string dir = copy("plain", as);
    std::string text = zarray;
    const size_t p = text.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    if (p != std::string::npos) text.replace(p, from.size(), to);
    write_text(dir + "/.zarray", text);
    return dir;
  };
  expect_clean_failure(edit("h_lzma", "\"compressor\": null", "\"compressor\": {\"id\": \"lzma\"}"),
                       {"h_lzma/.zarray", "\"lzma\" is not supported"});
  expect_clean_failure(edit("h_filters", "\"filters\": null", "\"filters\": [{\"id\": \"delta\", \"dtype\": \"<u2\"}]"),
                       {"h_filters/.zarray", "filters (\"delta\")"});
  expect_clean_failure(edit("h_chunks", "\"chunks\": [\n        3,", "\"chunks\": ["),
                       {"h_chunks/.zarray", "chunk shape has 2 dimensions"});
  expect_clean_failure(edit("h_zero", "\"chunks\": [\n        3,", "\"chunks\": [\n        0,"),
                       {"h_zero/.zarray", "zero dimension"});
  expect_clean_failure(edit("h_absurd", "\"shape\": [\n        6,", "\"shape\": [\n        1099511627776,"),
                       {"h_absurd", "too large"});
  // A v3 shard whose index fails its CRC-32C, and one whose inner chunk lies beyond the file.
  sparsecast::test_support::V3Spec s;
  s.shape = {4, 6, 6};
  s.chunk = {4, 6, 6};
  s.inner = {2, 3, 3};
  std::vector<uint8_t> data(4 * 6 * 6 * 2, 5);
  for (const char* name : {"h_crc", "h_beyond"}) {
    fs::remove_all(at(name));
    sparsecast::test_support::write_v3_array(at(name), s, data);
    const std::string shard = at(name) + "/c/0/0/0";
    std::string bytes = slurp(shard);
    const size_t index = bytes.size() - 8 * 16 - 4;
    if (std::string(name) == "h_crc") {
      bytes[index + 9] ^= 1;
    } else {
      bytes[index + 3 * 16 + 6] = 1;  // inner chunk 3's offset += 2^48
      const uint32_t crc = sparsecast::zarr::crc32c(reinterpret_cast<const uint8_t*>(&bytes[index]), 8 * 16);
      std::memcpy(&bytes[index + 8 * 16], &crc, 4);
    }
    write_text(shard, bytes);
  }
  expect_clean_failure(at("h_crc"), {"h_crc/c/0/0/0", "CRC-32C"});
  expect_clean_failure(at("h_beyond"), {"h_beyond/c/0/0/0", "inner chunk 0.1.1", "beyond the shard"});
}

}  // namespace
