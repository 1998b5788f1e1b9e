// Zarr over HTTP end to end (issue 29 item 3): a Zarr v2 array (a chunk missing: the fill value),
// an OME-Zarr 0.4 group (both written by zarr-python) and a sharded Zarr v3 array (written by
// zarr_v3_fixture.hpp), served over loopback by `python3 -m http.server` (no Range support: the
// shards come back whole) and by tests/http_test_server.py (Range, latency, 503s, dropped
// connections, hostile answers). The URL must render the same bits, `info` say the same and
// `export` give the numpy array; each hostile server is one line and a non-zero exit, never a hang
// (every command runs under `timeout 30`).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <algorithm>
#include <cctype>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"
#include "zarr_v3_fixture.hpp"

extern char** environ;

namespace fs = std::filesystem;
using sparsecast::test_support::slurp;
using Result = sparsecast::test_support::CommandResult;

namespace {

const char* kFixtures = R"PY(
import sys, os
import numpy as np, zarr
from numcodecs import Blosc, Zstd
out = sys.argv[1]
rng = np.random.default_rng(29)
def save(name, a):
    open(os.path.join(out, name + ".raw"), "wb").write(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes())
z = zarr.open(os.path.join(out, "v2.zarr"), mode="w", shape=(24, 30, 36), chunks=(8, 10, 12), dtype=np.uint16,
              fill_value=7, compressor=Blosc(cname="zstd", clevel=3))
z[...] = rng.integers(0, 4000, (24, 30, 36), dtype=np.uint16)
os.remove(os.path.join(out, "v2.zarr", "1.1.1"))  # a missing chunk: the fill value (404 over HTTP)
save("v2", z[...])
g = zarr.open_group(os.path.join(out, "ome.zarr"), mode="w")
l0 = rng.integers(0, 255, (16, 24, 32), dtype=np.uint8)
g.create_dataset("0", data=l0, chunks=(8, 8, 8), compressor=Zstd())
g.create_dataset("1", data=l0[::2, ::2, ::2], chunks=(8, 8, 8), compressor=Zstd())
axes = [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
g.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
    {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [2.0, 0.5, 0.5]}]},
    {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [4.0, 1.0, 1.0]}]}]}]
save("ome0", l0)
# Chunks of whole 64x32x32 bricks: streamed in place (issue 29 item 2).
g = zarr.open_group(os.path.join(out, "inplace.zarr"), mode="w")
l0 = np.where(rng.random((64, 64, 128)) < 0.3, rng.integers(60, 255, (64, 64, 128)), 0).astype(np.uint8)
g.create_dataset("0", data=l0, chunks=(32, 32, 64), compressor=Zstd())
g.create_dataset("1", data=l0[::2, ::2, ::2], chunks=(32, 32, 64), compressor=Zstd())
g.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
    {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.0, 1.0, 1.0]}]},
    {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [2.0, 2.0, 2.0]}]}]}]
# Wider: 4 x 4 x 4 chunks of whole bricks at level 0 (those outside an ellipsoid not stored), 3
# levels; its index built over HTTP takes some 80 requests.
g = zarr.open_group(os.path.join(out, "wide.zarr"), mode="w")
zz, yy, xx = np.mgrid[0:128, 0:128, 0:256]
inside = ((zz - 64) / 62.0) ** 2 + ((yy - 64) / 62.0) ** 2 + ((xx - 128) / 124.0) ** 2 < 1
l0 = np.where(inside & (rng.random((128, 128, 256)) < 0.3), rng.integers(60, 255, (128, 128, 256)), 0).astype(np.uint8)
levels = [l0, l0[::2, ::2, ::2], l0[::4, ::4, ::4]]
for k, a in enumerate(levels):
    g.create_dataset(str(k), data=a, chunks=(32, 32, 64), compressor=Zstd(), write_empty_chunks=False)
g.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
    {"path": str(k), "coordinateTransformations": [{"type": "scale", "scale": [2.0 ** k] * 3}]} for k in range(3)]}]
)PY";

// A server process on a free loopback port: started with `argv`, its port read from the first
// line it prints ("... port N ..."), stopped (SIGTERM, then reaped) when the object goes.
class Server {
 public:
  explicit Server(const std::vector<std::string>& argv) {
    int fds[2];
    if (::pipe(fds) != 0) return;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    if (posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&actions);
    ::close(fds[1]);
    std::string line;
    // At most 10 s for the first line.
    for (pollfd p{fds[0], POLLIN, 0}; pid_ > 0 && ::poll(&p, 1, 10000) > 0;) {
      char c;
      if (::read(fds[0], &c, 1) != 1 || c == '\n') break;
      line += c;
    }
    ::close(fds[0]);
    const size_t at = line.find("port ");
    if (at != std::string::npos) port_ = std::atoi(line.c_str() + at + 5);
  }
  ~Server() {
    if (pid_ > 0) {
      ::kill(pid_, SIGTERM);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  int port() const { return port_; }
  std::string url(const std::string& path) const { return "http://127.0.0.1:" + std::to_string(port_) + "/" + path; }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
};

class HttpCli : public sparsecast::test_support::PythonFixtureSuite<HttpCli> {
 protected:
  static void SetUpTestSuite() {
    if (!write_fixtures(kFixtures, {"zarr", "numcodecs", "numpy"})) return;
    // A sharded v3 array (zarr 2.13 writes no v3): 2 x 2 x 2 shards of 2 x 2 x 2 inner chunks,
    // the index at the end with its CRC-32C.
    sparsecast::test_support::V3Spec s;
    s.shape = {20, 24, 28};
    s.chunk = {10, 12, 14};
    s.inner = {5, 6, 7};
    s.codec.kind = sparsecast::zarr::Compressor::Zstd;
    std::vector<uint8_t> data(20 * 24 * 28 * 2);
    for (size_t i = 0; i < data.size(); ++i) data[i] = uint8_t((i * 2654435761u) >> 13);
    sparsecast::test_support::write_v3_array(at("v3.zarr"), s, data);
    // The same with inner chunk 3 of shard c/0/0/0 placed past the shard's end.
    sparsecast::test_support::write_v3_array(at("beyond.zarr"), s, data);
    std::string bytes = slurp(at("beyond.zarr/c/0/0/0"));
    const size_t index = bytes.size() - 8 * 16 - 4;
    bytes[index + 3 * 16 + 6] = 1;  // offset += 2^48
    const uint32_t crc = sparsecast::zarr::crc32c(reinterpret_cast<const uint8_t*>(&bytes[index]), 8 * 16);
    std::memcpy(&bytes[index + 8 * 16], &crc, 4);
    std::ofstream(at("beyond.zarr/c/0/0/0"), std::ios::binary) << bytes;
  }
  static std::string python() { return sparsecast::test_support::fixture_python(); }
  // python3 -m http.server over the fixtures' folder.
  static Server plain_server() {
    return Server({python(), "-u", "-m", "http.server", "--bind", "127.0.0.1", "--directory", dir_->path().string(), "0"});
  }
  static Server test_server(const std::vector<std::string>& options) {
    std::vector<std::string> argv = {python(), "-u", std::string(SPARSECAST_SOURCE_DIR) + "/tests/http_test_server.py",
                                     dir_->path().string()};
    argv.insert(argv.end(), options.begin(), options.end());
    return Server(argv);
  }
  Result run(const std::string& args) {
    return sparsecast::test_support::run_shell("timeout 30 " + std::string(SPARSECAST_EXE) + " " + args, dir_->path());
  }
  // `info --json` without the fields that name where the input is.
  nlohmann::json info(const std::string& input) {
    const Result r = run("info --json " + input);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    nlohmann::json j = nlohmann::json::parse(r.out, nullptr, false);
    if (j.is_discarded()) return j;
    j.erase("path");
    j.erase("input_bytes");
    j.erase("in_place_index");  // beside the local data, in the cache for a URL
    if (j.contains("metadata")) {
      j["metadata"].erase("source");
      if (j["metadata"].contains("source_metadata")) {
        j["metadata"]["source_metadata"].erase("array");
        j["metadata"]["source_metadata"].erase("group");
      }
    }
    return j;
  }
  // The URL renders the same PNG as the local path, and `info` says the same.
  void expect_same(const std::string& url, const std::string& local, const std::string& options = "") {
    const Result a = run("render " + url + " --size 64x48 -o " + at("url.png") + " " + options);
    ASSERT_EQ(a.exit_code, 0) << a.err;
    const Result b = run("render " + at(local) + " --size 64x48 -o " + at("local.png") + " " + options);
    ASSERT_EQ(b.exit_code, 0) << b.err;
    const std::string pa = slurp(at("url.png")), pb = slurp(at("local.png"));
    EXPECT_FALSE(pa.empty());
    EXPECT_TRUE(pa == pb) << url << " renders other bits than " << local;
    EXPECT_EQ(info(url), info(at(local))) << url;
  }
  // The command line's head for a URL run with a cache of its own (`name`, emptied: no index or
  // chunk left from another test) and a 30 s limit.
  std::string url_env(const std::string& name) {
    const std::string cache = at(name);
    fs::remove_all(cache);
    return "env XDG_CACHE_HOME=" + cache + " timeout 30 " + std::string(SPARSECAST_EXE);
  }
  // The test server's --access-log: (seconds, path) per request, in the order they arrived.
  static std::vector<std::pair<double, std::string>> access_log(const std::string& log) {
    std::ifstream in(log);
    std::vector<std::pair<double, std::string>> out;
    double t = 0;
    std::string path;
    while (in >> t >> path) out.emplace_back(t, path);
    return out;
  }
  // Exit 1, one line on stderr with every one of `words`, within the time limit.
  void expect_one_line(const std::string& args, const std::vector<std::string>& words) {
    const Result r = run(args);
    EXPECT_EQ(r.exit_code, 1) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    for (const auto& w : words) EXPECT_NE(r.err.find(w), std::string::npos) << "'" << w << "' in: " << r.err;
  }
};

TEST_F(HttpCli, PlainHttpServerRendersTheSameBits) {
  Server s = plain_server();
  ASSERT_GT(s.port(), 0) << "python3 -m http.server did not start";
  expect_same(s.url("v2.zarr"), "v2.zarr");
  expect_same(s.url("ome.zarr"), "ome.zarr");
  expect_same(s.url("v3.zarr"), "v3.zarr");  // shards read whole: http.server ignores Range
  // The voxels: the numpy array, the missing chunk (404) as the fill value 7.
  const Result e = run("export " + s.url("v2.zarr") + " -o " + at("v2.back.raw") + " --force");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  EXPECT_TRUE(slurp(at("v2.back.raw")) == slurp(at("v2.raw")));
  const Result c = run("convert " + s.url("ome.zarr") + " -o " + at("ome.scv") + " --force");
  ASSERT_EQ(c.exit_code, 0) << c.err;
  EXPECT_EQ(run("info " + s.url("ome.zarr")).out.find("on disk"), std::string::npos);
}

TEST_F(HttpCli, UrlStreamedInPlaceRendersTheLocalBits) {
  Server s = test_server({"--latency-ms", "5"});
  ASSERT_GT(s.port(), 0);
  const std::string cache = at("xdg-inplace");
  const std::string view = " --size 64x48 --residency sparse --device cpu -o ";
  const Result a = sparsecast::test_support::run_shell(
      url_env("xdg-inplace") + " render " + s.url("inplace.zarr") + view + at("inplace_url.png"), dir_->path());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  EXPECT_NE(a.err.find(cache + "/sparsecast/"), std::string::npos) << "a URL's index goes to the cache: " << a.err;
  const Result b = run("convert " + at("inplace.zarr") + " -o " + at("inplace.scv") + " --force");
  ASSERT_EQ(b.exit_code, 0) << b.err;
  const Result c = run("render " + at("inplace.scv") + view + at("inplace_local.png"));
  ASSERT_EQ(c.exit_code, 0) << c.err;
  EXPECT_FALSE(slurp(at("inplace_url.png")).empty());
  EXPECT_TRUE(slurp(at("inplace_url.png")) == slurp(at("inplace_local.png")));
}

// At a budget that leaves bricks out (a stand-in drawn for them), over a slow server: the URL's
// still is the local in-place render's bits (whatever order the chunks arrive in), each chunk is
// fetched once, and the chunks' reads overlap (started ahead of the decodes, more at once than the
// decoding threads).
TEST_F(HttpCli, UrlAtABudgetRendersTheLocalBitsFetchingEachChunkOnce) {
  const std::string log = at("budget-access.log");
  fs::remove(log);
  Server s = test_server({"--latency-ms", "100", "--access-log", log});
  ASSERT_GT(s.port(), 0);
  const std::string view = " --size 64x48 --residency sparse --device cpu --tf ramp:60:255 --budget 320K -o ";
  const std::string env = url_env("xdg-budget");
  const Result i = sparsecast::test_support::run_shell(env + " index " + s.url("inplace.zarr"), dir_->path());
  ASSERT_EQ(i.exit_code, 0) << i.err;
  fs::remove(log);  // the render's requests only
  const Result a = sparsecast::test_support::run_shell(
      env + " render " + s.url("inplace.zarr") + view + at("budget_url.png"), dir_->path());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  EXPECT_NE(a.err.find("stands in"), std::string::npos) << "the budget should leave bricks out: " << a.err;
  const Result b = run("render " + at("inplace.zarr") + view + at("budget_local.png"));
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_FALSE(slurp(at("budget_url.png")).empty());
  EXPECT_TRUE(slurp(at("budget_url.png")) == slurp(at("budget_local.png")));
  // "SECONDS PATH" per request: chunk requests of level 0 (8 chunks, one brick each).
  std::map<std::string, int> fetched;
  std::vector<double> starts;
  for (const auto& [t, path] : access_log(log))
    if (path.rfind("/inplace.zarr/0/", 0) == 0 && path.substr(path.rfind('/') + 1) != "zarr.json" &&
        path[path.rfind('/') + 1] != '.') {
      if (fetched[path]++ == 0) starts.push_back(t);
    }
  ASSERT_GE(fetched.size(), 2u) << slurp(log);
  for (const auto& [p, n] : fetched) EXPECT_EQ(n, 1) << p << " fetched " << n << " times";
  std::sort(starts.begin(), starts.end());
  size_t together = 0;  // requests that came within 50 ms (half the latency) of the first
  for (double x : starts) together += x - starts.front() < 0.05;
  EXPECT_GE(together, 2u) << "the chunks' reads should overlap:\n" << slurp(log) << a.err;
}

// The first image of a URL streamed in place (issue 29): `render --progressive` over a slow server
// with the default table (its histogram reads an external level of the store) draws a first frame
// with bricks still missing and nothing uncovered (the stand-in), then ends on the local bits. The
// metadata probes of the group and its levels go out together, and so do the histogram level's
// chunks: a handful of round trips before the first chunk, not one per file.
TEST_F(HttpCli, UrlProgressiveFirstImageComesEarlyAndEndsOnTheLocalBits) {
  const std::string log = at("first-access.log");
  Server s = test_server({"--latency-ms", "100", "--access-log", log});
  ASSERT_GT(s.port(), 0);
  const std::string env = url_env("xdg-first");
  const std::string view = " --size 64x48 --residency sparse --device cpu --budget 320K";
  const Result i = sparsecast::test_support::run_shell(env + " index " + s.url("inplace.zarr"), dir_->path());
  ASSERT_EQ(i.exit_code, 0) << i.err;
  fs::remove(log);  // the render's requests only
  const Result a = sparsecast::test_support::run_shell(env + " render " + s.url("inplace.zarr") + view +
                                                           " --progressive 3 -o " + at("first_url.png") + " --stats " +
                                                           at("first_url.json"),
                                                       dir_->path());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  const Result b = run("render " + at("inplace.zarr") + view + " -o " + at("first_local.png"));
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_FALSE(slurp(at("first_url.png")).empty());
  EXPECT_TRUE(slurp(at("first_url.png")) == slurp(at("first_local.png"))) << "the last frame is not the local bits";
  const nlohmann::json st = nlohmann::json::parse(slurp(at("first_url.json")), nullptr, false);
  ASSERT_TRUE(st.contains("progressive")) << slurp(at("first_url.json"));
  const nlohmann::json& p = st["progressive"];
  ASSERT_GE(p.size(), 2u);
  EXPECT_GT(p[0]["bricks_missing"].get<uint64_t>(), 0u) << "the first frame should come before the fine bricks";
  EXPECT_EQ(p[0]["blocks_uncovered"].get<uint64_t>(), 0u) << "the first frame should be complete (the stand-in)";
  EXPECT_GT(p.back()["bricks_resident"].get<uint64_t>(), p[0]["bricks_resident"].get<uint64_t>());
  EXPECT_LT(p[0]["since_process_start_ms"].get<double>(), p.back()["since_process_start_ms"].get<double>());
  // "SECONDS PATH" per request: metadata files, then chunks.
  std::vector<double> meta, chunks;
  for (const auto& [t, path] : access_log(log)) {
    const std::string name = path.substr(path.rfind('/') + 1);
    (name == "zarr.json" || name[0] == '.' ? meta : chunks).push_back(t);
  }
  ASSERT_FALSE(meta.empty());
  ASSERT_GE(chunks.size(), 2u) << slurp(log);
  // 3 levels of nodes (the group's parent, the group, its 2 levels) probed 4 files each: one
  // request after the other they take 12 x 100 ms; together, a few rounds.
  const double first = *std::min_element(meta.begin(), meta.end());
  EXPECT_LT(*std::max_element(meta.begin(), meta.end()) - first, 0.5) << "metadata read one file at a time:\n" << slurp(log);
  std::sort(chunks.begin(), chunks.end());
  size_t together = 0;  // the histogram's chunks: requests within 50 ms (half the latency) of the first
  for (double x : chunks) together += x - chunks.front() < 0.05;
  EXPECT_GE(together, 2u) << "the chunks' reads should overlap:\n" << slurp(log) << a.err;
}

// The first image of a URL with no index (issue 29): the index is built first, its chunks read
// with many requests in flight -- more than the 6 a server gets at first, once it has kept
// connections alive, and the reads of one row of chunks running on into the next -- so that it
// takes a few round trips, not one per handful of chunks; the last frame is the local bits.
TEST_F(HttpCli, UrlWithoutIndexBuildsItInFewRoundTripsAndEndsOnTheLocalBits) {
  const std::string log = at("noindex-access.log");
  fs::remove(log);
  const double latency = 0.1;
  Server s = test_server({"--latency-ms", "100", "--access-log", log});
  ASSERT_GT(s.port(), 0);
  const std::string env = url_env("xdg-noindex");
  const std::string view = " --size 64x48 --residency sparse --device cpu --tf ramp:60:255 --budget 1M";
  const Result a = sparsecast::test_support::run_shell(env + " render " + s.url("wide.zarr") + view +
                                                           " --progressive 3 -o " + at("noindex_url.png") +
                                                           " --stats " + at("noindex_url.json"),
                                                       dir_->path());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  EXPECT_NE(a.err.find("index: built"), std::string::npos) << "the index should be built first: " << a.err;
  const Result b = run("render " + at("wide.zarr") + view + " -o " + at("noindex_local.png"));
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_FALSE(slurp(at("noindex_url.png")).empty());
  EXPECT_TRUE(slurp(at("noindex_url.png")) == slurp(at("noindex_local.png"))) << "the last frame is not the local bits";
  const nlohmann::json st = nlohmann::json::parse(slurp(at("noindex_url.json")), nullptr, false);
  ASSERT_TRUE(st.contains("progressive")) << slurp(at("noindex_url.json"));
  // "SECONDS PATH" per request (when it arrived); the first request of each of level 0's chunks
  // ("/wide.zarr/0/Z.Y.X") is the index build's.
  std::map<std::string, double> first_ask;
  std::vector<double> all;
  for (const auto& [t, path] : access_log(log)) {
    all.push_back(t);
    first_ask.emplace(path, t);
  }
  std::vector<std::pair<double, int>> level0;  // (arrival, z row of chunks)
  for (const auto& [p, when] : first_ask)
    if (p.rfind("/wide.zarr/0/", 0) == 0 && std::isdigit(uint8_t(p[13]))) level0.emplace_back(when, std::atoi(p.c_str() + 13));
  std::sort(level0.begin(), level0.end());
  ASSERT_GE(level0.size(), 40u) << slurp(log);
  // Rounds: requests that arrived less than half a latency after the one before.
  size_t rounds = 0, mixed = 0;  // rounds with chunks of more than one z row
  for (size_t i = 0, j = 0; i < level0.size(); i = j) {
    std::map<int, int> rows;
    for (j = i; j < level0.size() && (j == i || level0[j].first - level0[j - 1].first < latency / 2); ++j)
      ++rows[level0[j].second];
    ++rounds;
    mixed += rows.size() > 1;
  }
  // At 6 at once, a row of 16 chunks after the other, 64 chunks take 12 rounds; with 32 at once
  // and the rows' reads run together, 3.
  EXPECT_LE(rounds, 4u) << "level 0's chunks took " << rounds << " round trips:\n" << slurp(log);
  EXPECT_GE(mixed, 1u) << "the next row's reads should start before the row's answers are in:\n" << slurp(log);
  std::sort(all.begin(), all.end());
  size_t most = 0;  // requests that arrived within half a latency of one another
  for (size_t i = 0; i < all.size(); ++i)
    most = std::max<size_t>(most, std::upper_bound(all.begin(), all.end(), all[i] + latency / 2) - all.begin() - i);
  EXPECT_GT(most, 6u) << "more than 6 requests should be in flight once connections are kept alive:\n" << slurp(log);
  // Metadata (4 rounds), the index's 3 levels, the render's chunks and the device: some 20
  // latencies; 25 at most (at 6 at once, a row after the other, level 0 alone takes 12).
  const double first_frame_s = st["progressive"][0]["since_process_start_ms"].get<double>() / 1000;
  EXPECT_LT(first_frame_s, 25 * latency) << "the first image came late\n" << slurp(log);
}

TEST_F(HttpCli, SlowFlakyServerStillRendersTheSameBits) {
  const std::string log = at("flaky.log");
  fs::remove(log);
  Server s = test_server({"--latency-ms", "10", "--fail", "0.1", "--drop", "0.05", "--max-failures", "1", "--log", log});
  ASSERT_GT(s.port(), 0);
  expect_same(s.url("v2.zarr"), "v2.zarr");
  expect_same(s.url("v3.zarr"), "v3.zarr");  // byte ranges: each shard's index, then its inner chunks
  const std::string failures = slurp(log);
  EXPECT_NE(failures.find("503 "), std::string::npos) << "no request was answered 503";
  EXPECT_NE(failures.find("drop "), std::string::npos) << "no connection was dropped";
}

TEST_F(HttpCli, HostileServersGiveOneLineNeverAHang) {
  const auto hostile = [&](const std::string& kind, const std::string& options, const std::vector<std::string>& words) {
    SCOPED_TRACE(kind);
    Server s = test_server({"--hostile", kind});
    ASSERT_GT(s.port(), 0);
    std::vector<std::string> w = words;
    w.push_back(s.url("v2.zarr/"));
    expect_one_line("info " + s.url("v2.zarr") + " " + options, w);
  };
  hostile("wrong-size", "", {"chunk"});
  hostile("never-ends", "--http-timeout 0.3", {"time-out", "--http-timeout"});
  hostile("endless", "", {"bytes, more than any encoding of the chunk's"});
  hostile("redirect-loop", "", {"redirects"});
  hostile("gzip-bomb", "", {"Content-Encoding \"gzip\""});
  hostile("forbidden", "", {"HTTP 403", "access denied"});
  hostile("unauthorized", "", {"HTTP 401"});
  Server s = test_server({});
  expect_one_line("info " + s.url("beyond.zarr"), {"beyond.zarr/c/0/0/0", "inner chunk 0.1.1", "beyond the shard"});
  expect_one_line("info " + s.url("absent.zarr"), {"absent.zarr", "neither a Zarr array nor a group"});
  expect_one_line("info http://127.0.0.1:1/x.zarr --http-timeout 1", {"127.0.0.1:1/x.zarr"});
}

}  // namespace

// libcurl and FFmpeg live in modules, loaded on the first URL or movie (util/module_loader): the
// program links neither, so that no command loads their ~135 shared objects at start (issue 31
// item 5). The URL tests above show the curl module found and working.
TEST(OptionalModules, TheProgramLinksNeitherLibcurlNorFfmpeg) {
  const fs::path dir = fs::temp_directory_path() / ("sparsecast-ldd-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const Result r = sparsecast::test_support::run_shell(std::string("ldd ") + SPARSECAST_EXE, dir);
  fs::remove_all(dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_NE(r.out.find("libc.so"), std::string::npos) << r.out;  // ldd did list it
  EXPECT_EQ(r.out.find("libcurl"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("libavcodec"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("libavformat"), std::string::npos) << r.out;
}
