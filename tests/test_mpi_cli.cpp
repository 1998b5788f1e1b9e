// `mpirun -np N sparsecast convert|export` (docs/mpi.md) through tools/mpirun.sh: the .scv of
// 1..4 ranks is the one-process file byte for byte (raw, TIFF stack, OME-Zarr inputs, and float
// +-0 whose summaries' zero signs follow the one-process fold order), each rank
// reads its share, the OME-Zarr export is the one-process export file by file, and a failing
// rank (unreadable slice, full disk, killed, SIGINT) ends the job with one line and no output.
#include <gtest/gtest.h>
#include <sched.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <thread>
#include <tuple>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace {

namespace fs = std::filesystem;
using sparsecast::test_support::CommandResult;
using sparsecast::test_support::slurp;

const std::string kMpirun = std::string(SPARSECAST_SOURCE_DIR) + "/tools/mpirun.sh";
const std::string kEnv = "env SOURCE_DATE_EPOCH=1 ";  // the same "created" in every .scv compared

// Why these tests cannot run here, or "".
std::string mpi_missing() {
#ifndef SPARSECAST_HAVE_MPI
  return "this build has no MPI (SPARSECAST_MPI=OFF or libopenmpi-dev missing: tools/setup.sh installs it)";
#else
  if (std::system("command -v mpirun >/dev/null 2>&1") != 0) return "mpirun not found (openmpi-bin: tools/setup.sh)";
  return "";
#endif
}

// Fixtures: a uint16 TIFF stack (multi-page, tifffile) and a uint8 OME-Zarr 0.4 image (zarr).
constexpr const char* kFixtures = R"(
import sys, os, numpy as np, tifffile, zarr
d = sys.argv[1]
z, y, x = np.mgrid[0:150, 0:36, 0:40]
stack = ((np.sin(x / 5.0) * np.cos(y / 7.0) + z / 150.0) * 900 + 1000).astype(np.uint16)
stack[:, :, :9] = 0
tifffile.imwrite(os.path.join(d, "stack.tif"), stack, photometric="minisblack")
z, y, x = np.mgrid[0:200, 0:40, 0:48]
v = (((x - 24) ** 2 + (y - 20) ** 2 + ((z - 100) / 3.0) ** 2) < 300).astype(np.uint8) * (z % 200).astype(np.uint8)
g = zarr.open_group(os.path.join(d, "v.ome.zarr"), mode="w")
g.create_dataset("0", data=v, chunks=(16, 16, 16))
g.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": a, "type": "space"} for a in "zyx"],
                          "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1]}]}]}]
# float32 +0, -0 and 1 at random: most blocks' minimum is a zero of either sign, and which one a
# summary keeps depends on the order the apron's voxels are folded in, across the ranks' borders too.
r = np.random.default_rng(7).integers(0, 3, size=(300, 56, 72))
np.where(r == 0, np.float32(0.0), np.where(r == 1, np.float32(-0.0), np.float32(1.0))).astype("<f4").tofile(
    os.path.join(d, "zeros.raw"))
# For the fault tests: a deflate-compressed stack whose page 100 (of 128: rank 1's of 2) holds
# garbage where its compressed strip is; only the rank that decodes it fails.
bad = os.path.join(d, "bad.tif")
tifffile.imwrite(bad, (np.arange(128 * 24 * 32) % 251).astype(np.uint8).reshape(128, 24, 32),
                 photometric="minisblack", compression="zlib")
with tifffile.TiffFile(bad) as t:
    at, n = t.pages[100].dataoffsets[0], t.pages[100].databytecounts[0]
with open(bad, "r+b") as f:
    f.seek(at)
    f.write(b"\xff" * n)
)";

class MpiCli : public sparsecast::test_support::PythonFixtureSuite<MpiCli> {
 protected:
  static void SetUpTestSuite() {
    mpi_skip_ = mpi_missing();
    if (!mpi_skip_.empty()) return;
    if (!write_fixtures(kFixtures, {"numpy", "tifffile", "zarr"})) return;
    // The raw input: made by sparsecast synth, 300 slices (ten brick layers of 32).
    sh(std::string(SPARSECAST_EXE) + " synth -o " + at("v.raw") + " --shape blobs --dims 72x56x300");
  }
  void SetUp() override {
    if (!mpi_skip_.empty()) GTEST_SKIP() << mpi_skip_;
    PythonFixtureSuite<MpiCli>::SetUp();
  }
  static CommandResult sh(const std::string& command) {
    return sparsecast::test_support::run_shell(command, dir_->path());
  }
  static CommandResult one(const std::string& args) { return sh(kEnv + SPARSECAST_EXE + " " + args); }
  static CommandResult ranks(int n, const std::string& args) {
    return sh(kEnv + kMpirun + " -np " + std::to_string(n) + " " + SPARSECAST_EXE + " " + args);
  }
  static std::set<std::string> listing(const std::string& dir) {
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
    return names;
  }
  static inline std::string mpi_skip_;
};

struct Input {
  const char* name;
  const char* args;  // convert's options for it
  uint32_t depth, brick_depth;
  uint64_t slice_bytes;
};

class MpiConvert : public MpiCli, public ::testing::WithParamInterface<Input> {};

// Each N: the same bytes as the one-process convert, and --stats: every rank read at most 1/N of
// the slices plus one brick layer (and its bytes, with the y aprons its bands read twice, at most
// 10 % more), the slices adding up to the input's.
TEST_P(MpiConvert, ByteIdenticalForEveryRankCount) {
  const Input& in = GetParam();
  const std::string input = at(in.name), ref = at(std::string(in.name) + ".one.scv");
  const CommandResult r1 = one("convert " + input + " " + in.args + " -o " + ref + " --force");
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  const std::regex line(R"(rank (\d+): read (\d+) bytes \([^)]*\), (\d+) slices)");
  for (int n = 1; n <= 4; ++n) {
    const std::string out = at(std::string(in.name) + ".np" + std::to_string(n) + ".scv");
    const CommandResult r = ranks(n, "convert " + input + " " + in.args + " -o " + out + " --force --stats");
    ASSERT_EQ(r.exit_code, 0) << "-np " << n << ": " << r.err;
    EXPECT_TRUE(slurp(out) == slurp(ref)) << "-np " << n << ": " << out << " differs from the one-process " << ref;
    uint64_t slices = 0;
    int rows = 0;
    const uint64_t share = (in.depth + n - 1) / n + in.brick_depth;
    std::istringstream lines(r.out);
    for (std::string l; std::getline(lines, l);) {
      std::smatch m;
      if (!std::regex_search(l, m, line)) continue;
      ++rows;
      const uint64_t bytes = std::stoull(m[2]), s = std::stoull(m[3]);
      slices += s;
      EXPECT_LE(s, share) << "-np " << n << ": " << l;
      EXPECT_LE(double(bytes), 1.1 * double(share * in.slice_bytes)) << "-np " << n << ": " << l;
    }
    EXPECT_EQ(rows, n) << r.out;
    EXPECT_EQ(slices, in.depth) << r.out;
  }
}

INSTANTIATE_TEST_SUITE_P(Inputs, MpiConvert,
                         ::testing::Values(Input{"v.raw", "--dims 72x56x300 --type uint8", 300, 32, 72 * 56},
                                           Input{"stack.tif", "", 150, 32, 40 * 36 * 2},
                                           Input{"v.ome.zarr", "", 200, 32, 48 * 40},
                                           Input{"zeros.raw", "--dims 72x56x300 --type float32", 300, 16, 72 * 56 * 4}),
                         [](const auto& info) {
                           std::string n = info.param.name;
                           return n == "zeros.raw"                             ? std::string("float_signed_zeros")
                                  : n.substr(n.find('.') + 1) == "raw" ? std::string("raw")
                                  : n == "stack.tif"                 ? std::string("tiff")
                                                                     : std::string("omezarr");
                         });

// Several channels (three raw inputs of one size) distribute too: at -np 2 and 3 the .scv is the
// one-process file byte for byte, each rank read only its share of every channel, and rank 0's
// progress line counts every rank's slices.
TEST_F(MpiCli, ChannelsByteIdentical) {
  std::string inputs;
  const char* shapes[] = {"blobs", "shells", "noise"};
  for (int c = 0; c < 3; ++c) {
    const std::string raw = at("ch" + std::to_string(c) + "_64x48x100_uint16.raw");
    ASSERT_EQ(sh(std::string(SPARSECAST_EXE) + " synth -o " + raw + " --shape " + shapes[c] +
                 " --dims 64x48x100 --type uint16 --seed " + std::to_string(c + 1))
                  .exit_code,
              0);
    inputs += raw + " ";
  }
  const std::string ref = at("channels.one.scv");
  const CommandResult r1 = one("convert " + inputs + "-o " + ref + " --force");
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  ASSERT_NE(r1.out.find("x 3 channels"), std::string::npos) << r1.out;
  const std::regex line(R"(rank (\d+): read (\d+) bytes \([^)]*\), (\d+) slices)");
  for (int n : {2, 3}) {
    const std::string out = at("channels.np" + std::to_string(n) + ".scv");
    const CommandResult r = ranks(n, "convert " + inputs + "-o " + out + " --force --stats");
    ASSERT_EQ(r.exit_code, 0) << "-np " << n << ": " << r.err;
    EXPECT_TRUE(slurp(out) == slurp(ref)) << "-np " << n << ": " << out << " differs from the one-process " << ref;
    uint64_t slices = 0;
    std::istringstream lines(r.out);
    for (std::string l; std::getline(lines, l);) {
      std::smatch m;
      if (!std::regex_search(l, m, line)) continue;
      slices += std::stoull(m[3]);
      EXPECT_LE(std::stoull(m[3]), 3u * ((100 + n - 1) / n + 32)) << "-np " << n << ": " << l;
    }
    EXPECT_EQ(slices, 3u * 100) << r.out;  // every channel's slices, each read by one rank
    // One progress line, rank 0's, for the whole job: every rank's slices of every channel.
    std::istringstream err(r.err);
    std::string last;
    int progress_lines = 0;
    for (std::string l; std::getline(err, l);)
      if (l.rfind("convert: ", 0) == 0) {
        ++progress_lines;
        EXPECT_NE(l.find(" of 300 slices"), std::string::npos) << l;
        last = l;
      }
    EXPECT_GE(progress_lines, 1) << r.err;
    EXPECT_LE(progress_lines, 11) << "a line per tenth, from rank 0 only: " << r.err;
    EXPECT_EQ(last.rfind("convert: 100% (300 of 300 slices", 0), 0u) << r.err;
  }
}

// Threads per rank (mpi::default_threads): by default each rank's share of the CPUs it may use
// (mpirun.sh binds nothing, so every rank has this test's mask: CPUs / ranks, at least 1);
// --threads N overrides it. --stats prints them with the rank's phases, which add up to at most
// its seconds.
TEST_F(MpiCli, DefaultThreadsShareTheCores) {
  cpu_set_t set;
  CPU_ZERO(&set);
  ASSERT_EQ(sched_getaffinity(0, sizeof set, &set), 0);
  const int cpus = CPU_COUNT(&set);
  const std::regex line(
      R"(rank (\d+): .*, ([0-9.]+) s \((\d+) threads?: slabs ([0-9.]+) s, of which reading ([0-9.]+) s; hand-over and top levels ([0-9.]+) s; placing ([0-9.]+) s; indexes and rename ([0-9.]+) s\))");
  const std::string input = at("v.raw") + " --dims 72x56x300 --type uint8";
  for (const auto& [n, threads, expected] : {std::tuple{2, 0, std::max(1, cpus / 2)}, std::tuple{3, 0, std::max(1, cpus / 3)},
                                             std::tuple{2, 3, 3}}) {
    const std::string out = at("threads.np" + std::to_string(n) + ".scv");
    const CommandResult r =
        ranks(n, "convert " + input + " -o " + out + " --force --stats --threads " + std::to_string(threads));
    ASSERT_EQ(r.exit_code, 0) << "-np " << n << ": " << r.err;
    int rows = 0;
    std::istringstream lines(r.out);
    for (std::string l; std::getline(lines, l);) {
      std::smatch m;
      if (!std::regex_search(l, m, line)) continue;
      ++rows;
      EXPECT_EQ(std::stoi(m[3]), expected) << "-np " << n << " --threads " << threads << " on " << cpus << " CPUs: " << l;
      double phases = 0;
      for (int i : {4, 6, 7, 8}) phases += std::stod(m[i]);
      EXPECT_LE(phases, std::stod(m[2]) + 0.02) << l;
      EXPECT_LE(std::stod(m[5]), std::stod(m[4]) * expected + 0.02) << "reading is a part of the slabs' time: " << l;
    }
    EXPECT_EQ(rows, n) << r.out;
  }
}

// Every file of the N-rank OME-Zarr export equals the one-process export's (Zarr v2 chunks and
// v3 shards), and nothing else is there.
TEST_F(MpiCli, ExportEqualFileByFile) {
  const std::string scv = at("export.scv");
  ASSERT_EQ(one("convert " + at("v.raw") + " --dims 72x56x300 --type uint8 -o " + scv + " --force").exit_code, 0);
  for (const char* version : {"2", "3"}) {
    const std::string ref = at(std::string("one.v") + version + ".ome.zarr");
    const CommandResult r1 = one("export " + scv + " -o " + ref + " --zarr-version " + version + " --force");
    ASSERT_EQ(r1.exit_code, 0) << r1.err;
    for (int n : {2, 3}) {
      const std::string out = at("np" + std::to_string(n) + ".v" + version + ".ome.zarr");
      const CommandResult r = ranks(n, "export " + scv + " -o " + out + " --zarr-version " + version + " --force");
      ASSERT_EQ(r.exit_code, 0) << r.err;
      std::map<std::string, std::string> a, b;
      for (const auto& e : fs::recursive_directory_iterator(ref))
        if (e.is_regular_file()) a[fs::relative(e.path(), ref).string()] = slurp(e.path().string());
      for (const auto& e : fs::recursive_directory_iterator(out))
        if (e.is_regular_file()) b[fs::relative(e.path(), out).string()] = slurp(e.path().string());
      EXPECT_GT(a.size(), 3u);
      EXPECT_EQ(a.size(), b.size()) << "v" << version << " -np " << n;
      for (const auto& [name, bytes] : a) {
        const auto it = b.find(name);
        ASSERT_NE(it, b.end()) << "v" << version << " -np " << n << ": " << name << " missing";
        EXPECT_TRUE(it->second == bytes) << "v" << version << " -np " << n << ": " << name << " differs";
      }
    }
  }
}

// One line on stderr naming `words`, a non-zero exit and `dir` as it was.
void expect_clean_failure(const CommandResult& r, const std::set<std::string>& before, const std::set<std::string>& after,
                          const std::vector<std::string>& words) {
  EXPECT_NE(r.exit_code, 0);
  std::string err;  // without the progress lines of rank 0
  std::istringstream lines(r.err);
  for (std::string l; std::getline(lines, l);)
    if (l.rfind("convert:", 0) != 0 && l.rfind("export:", 0) != 0) err += l + "\n";
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  for (const std::string& w : words) EXPECT_NE(err.find(w), std::string::npos) << "'" << w << "' not in: " << err;
  EXPECT_EQ(after, before) << "something was left behind";
}

TEST_F(MpiCli, UnreadableSliceEndsTheJob) {
  const auto before = listing(dir_->path().string());
  const CommandResult r = ranks(2, "convert " + at("bad.tif") + " -o " + at("bad.scv"));
  expect_clean_failure(r, before, listing(dir_->path().string()), {"rank 1 of 2", "error", "bad.tif", "100"});
}

TEST_F(MpiCli, FullDiskEndsTheJob) {
  const std::string mnt = at("small-disk");
  fs::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=256k") != 0) {
    fs::remove(mnt);
    GTEST_SKIP() << "cannot mount a 256 KiB tmpfs here (" << std::strerror(errno) << "; needs root and mount rights)";
  }
  // 800 KB of noise compress to about that: more than the disk holds.
  const CommandResult s = sh(std::string(SPARSECAST_EXE) + " synth -o " + at("noise.raw") + " --shape noise --dims 64x64x200");
  const CommandResult r = ranks(3, "convert " + at("noise.raw") + " --dims 64x64x200 --type uint8 -o " + mnt + "/o.scv");
  const auto left = listing(mnt);
  // A rank may still be exiting when mpirun has returned (seen under CI's load: EBUSY): give the
  // job's processes 10 s to let go of the disk, then detach it whatever holds it.
  bool unmounted = ::umount(mnt.c_str()) == 0;
  for (int i = 0; i < 200 && !unmounted && errno == EBUSY; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    unmounted = ::umount(mnt.c_str()) == 0;
  }
  if (!unmounted) ::umount2(mnt.c_str(), MNT_DETACH);
  std::error_code ec;
  fs::remove(mnt, ec);
  fs::remove(at("noise.raw"), ec);
  EXPECT_TRUE(unmounted) << "a process still held the small disk 10 s after the job ended";
  ASSERT_EQ(s.exit_code, 0);
  expect_clean_failure(r, {}, left, {"rank ", "No space left on device"});
}

// Starts the wrapper (bash, then mpirun, then the ranks) with `args`; returns its pid.
pid_t start(const std::string& args, const std::string& err) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::setpgid(0, 0);  // its own process group, as a terminal's job: Ctrl-C goes to all of it
    const std::string cmd = "exec " + kEnv + kMpirun + " " + args + " >/dev/null 2>" + err;
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

std::vector<pid_t> children(pid_t pid) {
  std::vector<pid_t> kids;
  std::error_code ec;
  for (const auto& t : fs::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec)) {
    std::ifstream in(t.path() / "children");
    for (pid_t k; in >> k;) kids.push_back(k);
  }
  return kids;
}

// Waits for the job's two ranks (children of mpirun, the wrapper's child) and returns mpirun's pid
// and the ranks'; 0 if they did not appear within 10 s.
pid_t wait_for_ranks(pid_t wrapper, std::vector<pid_t>& ranks_out) {
  for (int i = 0; i < 1000; ++i) {
    for (pid_t mpirun : children(wrapper)) {
      ranks_out = children(mpirun);
      if (ranks_out.size() == 2) return mpirun;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return 0;
}

// A rank killed mid-run (SIGKILL: no handler runs), then Ctrl-C (SIGINT to the job's process
// group): either way the job ends
// within seconds, non-zero, with one line, and leaves nothing (the killed rank's spool was nameless,
// rank 0's temporary file is removed by the SIGTERM mpirun sends the others).
TEST_F(MpiCli, KilledRankOrSigintEndsTheJob) {
  // A slow convert: 24 MiB of noise at zstd level 19, about 3 s on two ranks (mpirun takes about
  // a second to stop the ranks after a Ctrl-C).
  ASSERT_EQ(sh(std::string(SPARSECAST_EXE) + " synth -o " + at("slow.raw") + " --shape noise --dims 128x128x1536").exit_code, 0);
  for (const bool kill_rank : {true, false}) {
    const auto before = listing(dir_->path().string());
    const std::string err = at("job.err");
    const auto t0 = std::chrono::steady_clock::now();
    const pid_t wrapper = start("-np 2 " + std::string(SPARSECAST_EXE) + " convert " + at("slow.raw") +
                                    " --dims 128x128x1536 --type uint8 -o " + at("slow.scv") + " --zstd-level 19",
                                err);
    std::vector<pid_t> rank_pids;
    const pid_t mpirun = wait_for_ranks(wrapper, rank_pids);
    ASSERT_NE(mpirun, 0) << "the ranks did not start";
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // into the conversion
    if (kill_rank)
      ::kill(rank_pids.back(), SIGKILL);
    else
      ::kill(-wrapper, SIGINT);  // Ctrl-C
    int status = 0;
    ::waitpid(wrapper, &status, 0);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    CommandResult r;
    r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.err = slurp(err);
    fs::remove(err);
    SCOPED_TRACE(kill_rank ? "SIGKILL to a rank" : "SIGINT to mpirun");
    EXPECT_LT(seconds, 10.0);
    expect_clean_failure(r, before, listing(dir_->path().string()), {"error"});
  }
  fs::remove(at("slow.raw"));
}

}  // namespace
