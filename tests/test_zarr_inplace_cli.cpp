// OME-Zarr streamed in place (issue 29 item 2): `sparsecast index` builds the sidecar index of a
// group written by zarr-python (2.13), render/info/stream read the bricks from the Zarr chunks
// through it, and the full-budget image equals, bit for bit, the render of the .scv that convert
// makes of the same group; a stale index (metadata or a chunk's size changed), a corrupt one and
// a data directory the index cannot be written beside.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace fs = std::filesystem;

namespace {

// A 128x96x64 uint8 group (z, y, x chunks of 32, 32, 64: whole 64x32x32 bricks): a noisy shell
// in an empty box, level 1 by striding; the brick file's level 2 is computed into the index.
const char* kFixture = R"PY(
import sys, os
import numpy as np, zarr
from numcodecs import Blosc, Zstd
out = sys.argv[1]
rng = np.random.default_rng(7)
z, y, x = np.mgrid[0:64, 0:96, 0:128]
r = np.sqrt(((z - 32) / 28.0) ** 2 + ((y - 48) / 40.0) ** 2 + ((x - 64) / 52.0) ** 2)
l0 = np.where(np.abs(r - 0.8) < 0.12, 120 + rng.integers(0, 100, r.shape), 0).astype(np.uint8)
g = zarr.open_group(os.path.join(out, "heart.zarr"), mode="w")
g.create_dataset("0", data=l0, chunks=(32, 32, 64), compressor=Blosc(cname="zstd", clevel=3))
g.create_dataset("1", data=l0[::2, ::2, ::2], chunks=(32, 32, 64), compressor=Zstd(level=3))
axes = [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
g.attrs["multiscales"] = [{"version": "0.4", "name": "heart", "axes": axes,
    "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.0, 1.0, 1.0]}]},
                 {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [2.0, 2.0, 2.0]}]}]}]
)PY";

// Rewrites chunk (0, 0, 0) of level 0 of the group at argv[1] with other voxels (another size).
const char* kRewriteChunk = R"PY(
import sys, numpy as np, zarr
a = zarr.open(sys.argv[1] + "/0", mode="r+")
a[0:32, 0:32, 0:64] = np.random.default_rng(3).integers(0, 255, (32, 32, 64), dtype=np.uint8)
)PY";

using sparsecast::test_support::slurp;
using Result = sparsecast::test_support::CommandResult;

class ZarrInPlaceCli : public sparsecast::test_support::PythonFixtureSuite<ZarrInPlaceCli> {
 protected:
  static void SetUpTestSuite() { write_fixtures(kFixture, {"zarr", "numcodecs", "numpy"}); }
  Result run(const std::string& args, const std::string& env = "") {
    return sparsecast::test_support::run_sparsecast(args, dir_->path(), env);
  }
  // A fresh copy of the fixture (each test breaks its own).
  std::string copy(const std::string& as) {
    fs::remove_all(at(as));
    fs::copy(at("heart.zarr"), at(as), fs::copy_options::recursive);
    return at(as);
  }
  static constexpr const char* kView = " --size 64x64 --view +z --residency sparse --device cpu";
  // The PNG of `input` rendered at full budget.
  std::string render(const std::string& input, const std::string& png, Result* r = nullptr,
                     const std::string& env = "") {
    const Result res = run("render " + input + kView + " -o " + at(png), env);
    if (r) *r = res;
    EXPECT_EQ(res.exit_code, 0) << res.err;
    return slurp(at(png));
  }
  std::string converted_png() {
    const Result c = run("convert " + at("heart.zarr") + " -o " + at("heart.scv") + " --force");
    EXPECT_EQ(c.exit_code, 0) << c.err;
    return render(at("heart.scv"), "converted.png");
  }
  static size_t lines(const std::string& s) { return size_t(std::count(s.begin(), s.end(), '\n')); }
};

TEST_F(ZarrInPlaceCli, IndexThenRenderEqualsTheConvertedFile) {
  const std::string data = copy("a.zarr");
  const Result i = run("index " + data);
  ASSERT_EQ(i.exit_code, 0) << i.err;
  const std::string index = data + "/.sparsecast-index.scv";
  ASSERT_TRUE(fs::exists(index)) << i.out;
  EXPECT_NE(i.out.find("2 in place"), std::string::npos) << i.out;
  // Metadata only for the in-place levels: far smaller than the voxels (768 KiB at level 0).
  EXPECT_LT(fs::file_size(index), 64u << 10);
  Result r;
  const std::string got = render(data, "inplace.png", &r);
  EXPECT_EQ(r.err.find("index: built"), std::string::npos) << "the fresh index was rebuilt: " << r.err;
  const std::string want = converted_png();
  ASSERT_FALSE(want.empty());
  EXPECT_TRUE(got == want) << "the in-place image differs from the converted file's";
  EXPECT_TRUE(render(index, "index.png") == want) << "the index file rendered directly differs";
}

TEST_F(ZarrInPlaceCli, RenderBuildsAMissingIndexAndSaysWhere) {
  const std::string data = copy("b.zarr");
  Result r;
  const std::string got = render(data, "b.png", &r);
  EXPECT_NE(r.err.find("absent"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(data + "/.sparsecast-index.scv"), std::string::npos) << r.err;
  EXPECT_TRUE(got == converted_png());
}

TEST_F(ZarrInPlaceCli, ChangedMetadataMakesTheIndexStaleAndRebuilt) {
  const std::string data = copy("c.zarr");
  ASSERT_EQ(run("index " + data).exit_code, 0);
  std::string zattrs = slurp(data + "/.zattrs");
  zattrs.insert(zattrs.find('{') + 1, "\"edited\": 1,");
  std::ofstream(data + "/.zattrs") << zattrs;
  // The index file read directly: one line naming the staleness, no image.
  const Result direct = run("render " + data + "/.sparsecast-index.scv" + kView + " -o " + at("c1.png"));
  EXPECT_NE(direct.exit_code, 0);
  EXPECT_EQ(lines(direct.err), 1u) << direct.err;
  EXPECT_NE(direct.err.find("metadata of level 0"), std::string::npos) << direct.err;
  EXPECT_FALSE(fs::exists(at("c1.png")));
  // render of the data: rebuilt, with a note, and the right image.
  Result r;
  const std::string got = render(data, "c.png", &r);
  EXPECT_NE(r.err.find("stale"), std::string::npos) << r.err;
  EXPECT_TRUE(got == converted_png());
}

TEST_F(ZarrInPlaceCli, ChangedChunkSizeMakesTheIndexStaleAndRebuilt) {
  const std::string data = copy("d.zarr");
  ASSERT_EQ(run("index " + data).exit_code, 0);
  const auto before = fs::file_size(data + "/0/0.0.0");
  ASSERT_TRUE(sparsecast::test_support::run_python(kRewriteChunk, {data}));
  ASSERT_NE(fs::file_size(data + "/0/0.0.0"), before);
  const Result direct = run("render " + data + "/.sparsecast-index.scv" + kView + " -o " + at("d1.png"));
  EXPECT_NE(direct.exit_code, 0);
  EXPECT_EQ(lines(direct.err), 1u) << direct.err;
  EXPECT_NE(direct.err.find("changed size"), std::string::npos) << direct.err;
  Result r;
  const std::string got = render(data, "d.png", &r);
  EXPECT_NE(r.err.find("stale"), std::string::npos) << r.err;
  // The rebuilt index draws the new voxels: what convert makes of the changed group.
  const Result c = run("convert " + data + " -o " + at("d.scv") + " --force");
  ASSERT_EQ(c.exit_code, 0) << c.err;
  EXPECT_TRUE(got == render(at("d.scv"), "d_converted.png"));
}

TEST_F(ZarrInPlaceCli, CacheDirectoryWhenAskedOrNotWritable) {
  const std::string data = copy("e.zarr");
  const std::string cache = at("xdg");
  const std::string env = "XDG_CACHE_HOME=" + cache;
  const Result i = run("index " + data + " --cache", env);
  ASSERT_EQ(i.exit_code, 0) << i.err;
  EXPECT_FALSE(fs::exists(data + "/.sparsecast-index.scv"));
  size_t found = 0;
  for (const auto& e : fs::directory_iterator(cache + "/sparsecast")) found += e.path().extension() == ".scv";
  EXPECT_EQ(found, 1u);
  if (::geteuid() == 0) {
    // root writes into a read-only directory: the cache is reached through --cache above only.
    std::printf("note: read-only data directory not tried as root (root may write it)\n");
    return;
  }
  fs::permissions(data, fs::perms::owner_write | fs::perms::group_write | fs::perms::others_write,
                  fs::perm_options::remove);
  Result r;
  render(data, "e.png", &r, env);
  EXPECT_EQ(r.err.find("index: built"), std::string::npos) << "the cached index was not found: " << r.err;
  fs::permissions(data, fs::perms::owner_write, fs::perm_options::add);
}

TEST_F(ZarrInPlaceCli, CorruptIndexIsRebuiltOrOneLine) {
  const std::string data = copy("f.zarr");
  ASSERT_EQ(run("index " + data).exit_code, 0);
  const std::string index = data + "/.sparsecast-index.scv";
  fs::resize_file(index, fs::file_size(index) / 2);
  const Result direct = run("info " + index);
  EXPECT_NE(direct.exit_code, 0);
  EXPECT_EQ(lines(direct.err), 1u) << direct.err;
  Result r;
  const std::string got = render(data, "f.png", &r);
  EXPECT_NE(r.err.find("unreadable"), std::string::npos) << r.err;
  EXPECT_TRUE(got == converted_png());
}

TEST_F(ZarrInPlaceCli, InfoOnAnInPlaceZarr) {
  const std::string data = copy("g.zarr");
  Result r = run("info " + data);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("in-place index: " + data + "/.sparsecast-index.scv (absent)"), std::string::npos) << r.out;
  ASSERT_EQ(run("index " + data).exit_code, 0);
  r = run("info " + data);
  EXPECT_NE(r.out.find("(fresh)"), std::string::npos) << r.out;
  r = run("info --json " + data + "/.sparsecast-index.scv");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["in_place"]["location"], data);
  EXPECT_EQ(j["in_place"]["external_levels"], 2);
  EXPECT_EQ(j["dims"], nlohmann::json({128, 96, 64}));
  // The residency under a table, from the index, equals the converted file's.
  ASSERT_EQ(run("convert " + data + " -o " + at("g.scv") + " --force").exit_code, 0);
  const Result a = run("info --json --tf ramp:100:255 " + data), b = run("info --json --tf ramp:100:255 " + at("g.scv"));
  ASSERT_EQ(a.exit_code, 0) << a.err;
  EXPECT_EQ(nlohmann::json::parse(a.out)["bricks_occupied"], nlohmann::json::parse(b.out)["bricks_occupied"]);
}

}  // namespace

// With no index, render creates its device while the index is built (app/cmd_render,
// ensure_zarr_index's `beside`): the device line once, the converted file's bits; and when the
// build fails, its one line alone (the device made beside it says nothing).
TEST_F(ZarrInPlaceCli, DeviceMadeBesideTheIndexBuildSpeaksOnceAndOnlyOnSuccess) {
  const std::string data = copy("d.zarr");
  Result r;
  const std::string got = render(data, "d.png", &r);
  EXPECT_NE(r.err.find("index: built"), std::string::npos) << r.err;
  size_t devices = 0;
  for (size_t at = r.err.find("device: "); at != std::string::npos; at = r.err.find("device: ", at + 1)) ++devices;
  EXPECT_EQ(devices, 1u) << r.err;
  EXPECT_TRUE(got == converted_png());

  const std::string broken = copy("e.zarr");
  for (const auto& f : fs::directory_iterator(broken + "/0"))
    if (f.path().filename().string()[0] != '.') {
      std::ofstream(f.path(), std::ios::binary | std::ios::trunc) << "not a chunk";
      break;
    }
  const Result e = run("render " + broken + kView + " -o " + at("e.png"));
  EXPECT_NE(e.exit_code, 0);
  EXPECT_EQ(lines(e.err), 1u) << e.err;
  EXPECT_EQ(e.err.find("device: "), std::string::npos) << e.err;
  EXPECT_FALSE(fs::exists(at("e.png")));
}
