// Hostile inputs end to end (issue 16): each case reproduced a crash, a hang, runaway memory or a
// wrong result with exit 0 before its fix; now each ends in a correct result or one clean line.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "core/image.hpp"
#include "scv_patch.hpp"
#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::ScvPatch;

// SPARSECAST_TEST_EXE runs these tests against another build (e.g. the one before the fixes, to
// see each test fail there).
std::string exe() {
  const char* other = std::getenv("SPARSECAST_TEST_EXE");
  return other && *other ? other : SPARSECAST_EXE;
}

using sparsecast::test_support::slurp;
using Result = sparsecast::test_support::CommandResult;

class Hostile : public ::testing::Test {
 protected:
  Result run(const std::string& args) {
    return sparsecast::test_support::run_shell(exe() + " " + args, dir_.path());
  }
  // Exit 1 or 2, no signal, one line on stderr containing `words`.
  void expect_clean_failure(const std::string& args, const std::string& words) {
    const Result r = run(args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
    EXPECT_NE(r.err.find(words), std::string::npos) << args << ": expected '" << words << "' in: " << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
  }
  std::string synth(const std::string& name, const std::string& args) {
    const std::string path = dir_.file(name);
    EXPECT_EQ(run("synth -o " + path + " " + args).exit_code, 0);
    return path;
  }
  std::string convert(const std::string& raw, const std::string& name) {
    const std::string path = dir_.file(name);
    const Result r = run("convert " + raw + " -o " + path);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return path;
  }
  nlohmann::json stats(const std::string& path) { return nlohmann::json::parse(slurp(path)); }
  sparsecast::test_support::TempDir dir_;
};

// Starts the command in the background (stdout/stderr to files), with signal `ignored` set to
// SIG_IGN if given (as nohup does); returns its pid.
pid_t spawn(const std::string& args, const std::string& log, int ignored = 0) {
  const pid_t pid = fork();
  if (pid == 0) {
    if (ignored) signal(ignored, SIG_IGN);
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    execl("/bin/sh", "sh", "-c", ("exec " + exe() + " " + args).c_str(), nullptr);
    _exit(127);
  }
  return pid;
}

bool has_temporary(const std::filesystem::path& dir) {
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp-") != std::string::npos) return true;
  return false;
}

}  // namespace

TEST_F(Hostile, DeeplyNestedJsonIsOneLineEverywhereJsonIsRead) {
  const std::string vol = synth("s_32x32x32_uint8.raw", "--shape shells --dims 32x32x32");
  // Valid JSON 100,000 levels deep where the parsers walk and re-serialise it (a 2D-TF row's
  // points, a scene's inline transfer function): SIGSEGV from recursion before.
  const std::string deep = std::string(100000, '[') + std::string(100000, ']');
  const std::string png = " -o " + dir_.file("x.png") + " --size 16x16";
  std::ofstream(dir_.file("tf2d_file.json")) << R"({"rows": [{"gradient": 0, "points": )" << deep << "}]}";
  expect_clean_failure("render " + vol + png + " --tf2d " + dir_.file("tf2d_file.json"), "nested deeper than 64");
  std::ofstream(dir_.file("tf_file.json")) << R"({"points": )" << deep << "}";
  expect_clean_failure("render " + vol + png + " --tf " + dir_.file("tf_file.json"), "nested deeper than 64");
  std::ofstream(dir_.file("inline.json")) << R"({"volume": {"path": "s_32x32x32_uint8.raw"}, "transfer_function": {"points": )"
                                          << deep << "}}";
  expect_clean_failure("render --scene " + dir_.file("inline.json") + png, "nested deeper than 64");
  std::ofstream(dir_.file("tf2d.json"))
      << R"({"volume": {"path": "s_32x32x32_uint8.raw"}, "effects": {"transfer_2d": {"rows": [{"gradient": 0, "points": )"
      << deep << "}]}}}";
  expect_clean_failure("render --scene " + dir_.file("tf2d.json") + png, "nested deeper than 64");
  std::ofstream(dir_.file("huge.json")) << R"({"volume": {"path": "s_32x32x32_uint8.raw"}, "camera": {"fov": 1e400}})";
  expect_clean_failure("render --scene " + dir_.file("huge.json") + png, "(key 'fov') is outside the range of a double");
  expect_clean_failure("render --scene " + dir_.path().string() + png, "is a directory");

  // A brick file whose metadata is nested 100,000 deep (valid CRCs): info shows the volume and
  // warns about the metadata.
  const std::string scv = convert(vol, "s.scv");
  ScvPatch p = ScvPatch::load(scv);
  const std::string metadata = std::string(100000, '[') + std::string(100000, ']');
  p.directory.metadata_offset = p.append(metadata);
  p.directory.metadata_bytes = metadata.size();
  p.header.directory_offset = p.append(std::string(sparsecast::scv::directory_bytes(p.header.level_count), '\0'));
  p.write_header_and_directory();
  p.save(dir_.file("meta.scv"));
  const Result r = run("info " + dir_.file("meta.scv") + " --json");
  EXPECT_FALSE(r.signalled);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: the metadata of the brick file: JSON nested deeper"), std::string::npos) << r.err;
  EXPECT_TRUE(nlohmann::json::parse(r.out)["metadata"].is_null());
}

TEST_F(Hostile, AHeaderOf4294967295x1x1IsRefusedByInfoExportAndRender) {
  const std::string vol = synth("s_32x32x32_uint8.raw", "--shape shells --dims 32x32x32");
  const std::string scv = convert(vol, "s.scv");
  // Two forgeries with valid CRCs: the level count that the wrapping halving gave (2: (d + 1) / 2
  // wrapped to 0; info said "bricks: 0 total", export wrote 4 GiB of zeros, render died in
  // needed_bricks), and the count that the exact halving gives (27), whose directory is too short.
  for (const uint32_t levels : {2u, 27u}) {
    ScvPatch p = ScvPatch::load(scv);
    p.header.dims = {4294967295u, 1, 1};
    p.header.level_count = levels;
    // Level records as each halving rule computes them, so that only the sizes can be wrong.
    const auto summaries = p.directory.levels[0].summary_index_offset;
    p.directory.levels.clear();
    for (uint32_t l = 0; l < levels; ++l) {
      sparsecast::scv::Level lv = sparsecast::scv::expected_level_shape(p.header, l);
      if (levels == 2) {  // the wrapped shapes: (d + 63) / 64 = 0 bricks, level 1 is 0 wide
        lv.dims = {l == 0 ? 4294967295u : 0u, 1, 1};
        lv.bricks = {0, 1, 1};
        lv.blocks = {l == 0 ? 1073741823u : 1u, 1, 1};
      }
      lv.summary_index_offset = summaries;
      p.directory.levels.push_back(lv);
    }
    p.header.directory_offset = p.append(std::string(sparsecast::scv::directory_bytes(levels), '\0'));
    p.write_header_and_directory();
    const std::string bad = dir_.file("wide.scv");
    p.save(bad);
    expect_clean_failure("info " + bad, "wide.scv");
    expect_clean_failure("export " + bad + " -o " + dir_.file("out.raw"), "wide.scv");
    EXPECT_FALSE(std::filesystem::exists(dir_.file("out.raw")));
    expect_clean_failure("render " + bad + " -o " + dir_.file("x.png") + " --size 16x16", "wide.scv");
  }
}

TEST_F(Hostile, ProgressiveIsCappedAndCountsCorruptBricksLikeThePlainPath) {
  const std::string vol = synth("s_200x100x70_uint8.raw", "--shape shells --dims 200x100x70");
  const std::string scv = convert(vol, "s.scv");
  const std::string st = dir_.file("s.json"), common = " --size 48x40 --tf ramp:60:255 --stats " + st;
  const auto t0 = std::chrono::steady_clock::now();
  Result r = run("render " + scv + " -o " + dir_.file("p.png") + common + " --progressive 1000000");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);
  EXPECT_NE(r.err.find("1000000 batches requested"), std::string::npos) << r.err;
  auto j = stats(st);
  const uint64_t needed = j["bricks_occupied"].get<uint64_t>();
  EXPECT_EQ(j["progressive"].size(), needed + 1);

  // One needed brick corrupted (its CRC no longer matches): the progressive render warns and
  // counts it, as the one-shot render does (it said bricks_failed 0, bricks_missing 0).
  ScvPatch bad = ScvPatch::load(scv);
  ASSERT_TRUE(bad.corrupt_brick_payload(0, 60));
  bad.save(dir_.file("bad.scv"));
  for (const std::string mode : {"", " --progressive 3"}) {
    r = run("render " + dir_.file("bad.scv") + " -o " + dir_.file("b.png") + common + mode);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.err.find("could not be read"), std::string::npos) << mode << ": " << r.err;
    j = stats(st);
    EXPECT_EQ(j["bricks_failed"], 1) << mode;
    EXPECT_EQ(j["bricks_missing"], 1) << mode;
    EXPECT_EQ(j["bricks_resident"].get<uint64_t>(), needed - 1) << mode;
  }
}

TEST_F(Hostile, ACorruptCoarseStandInBrickIsReportedAndTheFrameStillRenders) {
  const std::string vol = synth("p_256x128x96_uint8.raw", "--shape shells --dims 256x128x96");
  const std::string scv = convert(vol, "p.scv");
  const std::string st = dir_.file("c.json"), common = " --size 48x40 --tf ramp:60:255 --budget 2M --block 4 --stats " + st;
  Result r = run("render " + scv + " -o " + dir_.file("ok.png") + common);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = stats(st);
  ASSERT_FALSE(j["coarse_level"].is_null()) << "the budget must make a coarser level stand in";
  const uint32_t coarse = j["coarse_level"].get<uint32_t>();
  const uint64_t coarse_resident = j["coarse_bricks_resident"].get<uint64_t>();
  ScvPatch bad = ScvPatch::load(scv);
  ASSERT_TRUE(bad.corrupt_brick_payload(coarse, 60));
  bad.save(dir_.file("bad.scv"));
  for (const std::string mode : {"", " --progressive 2"}) {
    r = run("render " + dir_.file("bad.scv") + " -o " + dir_.file("b.png") + common + mode);
    EXPECT_FALSE(r.signalled);
    EXPECT_EQ(r.exit_code, 0) << mode << ": " << r.err;  // exited 1 before: the coarse path did not catch it
    EXPECT_NE(r.err.find("of level " + std::to_string(coarse) + " is corrupt"), std::string::npos) << r.err;
    j = stats(st);
    EXPECT_GE(j["bricks_failed"].get<uint64_t>(), 1u) << mode;
    if (mode.empty()) {
      EXPECT_EQ(j["coarse_bricks_resident"].get<uint64_t>(), coarse_resident - 1);
    }
    EXPECT_TRUE(std::filesystem::exists(dir_.file("b.png")));
  }
}

TEST_F(Hostile, BudgetsMeanWhatTheySayAndThePagePoolStaysWithinThem) {
  const std::string vol = synth("s_200x100x70_uint8.raw", "--shape shells --dims 200x100x70");
  const std::string scv = convert(vol, "s.scv");
  const std::string st = dir_.file("b.json"), png = " -o " + dir_.file("x.png") + " --size 48x40 --tf ramp:60:255";
  expect_clean_failure("render " + scv + png + " --budget 0.5", "at least one byte");  // became the default
  Result r = run("render " + scv + png + " --budget 0.5M --stats " + st);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = stats(st);
  EXPECT_EQ(j["budget_bytes"], 512 * 1024);
  // The pool grew in 16 MiB chunks: 16 MiB of pages under a 448 KiB budget.
  r = run("render " + scv + png + " --budget 448K --stats " + st);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = stats(st);
  EXPECT_LE(j["page_pool_bytes"].get<uint64_t>() + j["overhead_bytes"].get<uint64_t>(), 448u * 1024) << j.dump();
  EXPECT_GT(j["bricks_resident"].get<uint64_t>(), 0u);
}

TEST_F(Hostile, ARampOverTheWholeDoubleRangeIsNotBlack) {
  const std::string vol = synth("s_32x32x32_uint8.raw", "--shape shells --dims 32x32x32");
  const Result r = run("render " + vol + " -o " + dir_.file("r.png") + " --size 16x16 --tf ramp:-1e308:1e308");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  unsigned w = 0, h = 0;
  const auto rgba = sparsecast::read_png_rgba8(dir_.file("r.png"), w, h);
  EXPECT_GT(*std::max_element(rgba.begin(), rgba.end()), 100) << "rendered black: the ramp's span overflowed";
  expect_clean_failure("render " + vol + " -o " + dir_.file("r.png") + " --range -1e308:1e308", "largest double");
  // A spacing whose extent overflows said "camera eye, at and up must be finite".
  expect_clean_failure("render " + vol + " -o " + dir_.file("r.png") + " --spacing 1e308,1e308,1e308",
                       "larger than 1e11 world units");
}

TEST_F(Hostile, OutputsHaveOneWriterAndADirectoryIsRefusedUpFront) {
  const std::string vol = synth("n_256x256x64_uint8.raw", "--shape noise --dims 256x256x64");
  std::filesystem::create_directory(dir_.file("d"));
  const auto t0 = std::chrono::steady_clock::now();
  expect_clean_failure("convert " + vol + " -o " + dir_.file("d") + " --force", "is a directory");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  // Two converts to one output: exactly one succeeds, whichever order they finish in (both
  // exited 0 before and one silently replaced the other).
  const std::string out = dir_.file("same.scv");
  const pid_t a = spawn("convert " + vol + " -o " + out, dir_.file("a.log"));
  const pid_t b = spawn("convert " + vol + " -o " + out, dir_.file("b.log"));
  int sa = 0, sb = 0;
  waitpid(a, &sa, 0);
  waitpid(b, &sb, 0);
  ASSERT_TRUE(WIFEXITED(sa) && WIFEXITED(sb));
  EXPECT_EQ((WEXITSTATUS(sa) == 0) + (WEXITSTATUS(sb) == 0), 1) << slurp(dir_.file("a.log")) << slurp(dir_.file("b.log"));
  const std::string loser = slurp(dir_.file(WEXITSTATUS(sa) == 0 ? "b.log" : "a.log"));
  EXPECT_TRUE(loser.find("another writer") != std::string::npos || loser.find("exists") != std::string::npos) << loser;
  EXPECT_FALSE(has_temporary(dir_.path()));
  EXPECT_EQ(run("info " + out).exit_code, 0);
}

// timeout(1) sends its signal to the child and then to the child's process group: the run gets
// it twice. A second signal while the handler was still removing a large temporary store killed
// the run before it had finished (the first handler had restored the default action): a partial
// store was left behind. The signals wait now until the removals are done.
TEST_F(Hostile, ASecondSignalWhileTheTemporariesAreRemovedWaitsForThem) {
  const std::string vol = synth("n_256x256x64_uint8.raw", "--shape noise --dims 256x256x64");
  const std::string scv = convert(vol, "n.scv");
  const std::string out = dir_.file("many.zarr");
  // 8^3 chunks: 8,192 chunk files at level 0, thousands of unlinks for the handler.
  const pid_t pid = spawn("export " + scv + " -o " + out + " --format ome-zarr --chunk 8,8,8", dir_.file("log"));
  auto files = [&] {
    size_t n = 0;
    std::error_code ec;
    for (auto it = std::filesystem::recursive_directory_iterator(dir_.path(), ec);
         !ec && it != std::filesystem::recursive_directory_iterator(); it.increment(ec))
      n += it->path().string().find(".tmp-") != std::string::npos;
    return n;
  };
  const auto t0 = std::chrono::steady_clock::now();
  while (files() < 3000 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30))
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  ASSERT_GE(files(), 3000u) << slurp(dir_.file("log"));
  kill(pid, SIGINT);
  std::this_thread::sleep_for(std::chrono::milliseconds(2));  // the handler is unlinking by now
  kill(pid, SIGINT);
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGINT) << slurp(dir_.file("log"));
  EXPECT_FALSE(has_temporary(dir_.path())) << files() << " files of the temporary store left";
  EXPECT_FALSE(std::filesystem::exists(out));
}

// A FIFO as the input: refused at once (the brick-file probe's open blocked before the readers
// could say it is not a regular file).
TEST_F(Hostile, AFifoInputIsRefusedNotWaitedOn) {
  const std::string fifo = dir_.file("p_8x8x8_uint8.raw");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  for (const std::string& command : {"convert " + fifo + " -o " + dir_.file("o.scv"), "render " + fifo + " -o " +
                                     dir_.file("o.png")}) {
    const pid_t pid = spawn(command, dir_.file("log"));
    int status = 0;
    const auto t0 = std::chrono::steady_clock::now();
    while (waitpid(pid, &status, WNOHANG) == 0) {
      if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(20)) {
        kill(pid, SIGKILL);
        waitpid(pid, &status, 0);
        ADD_FAILURE() << command << ": still waiting on the FIFO after 20 s";
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << command;
    EXPECT_NE(slurp(dir_.file("log")).find("not a regular file"), std::string::npos) << slurp(dir_.file("log"));
  }
}

// SIGINT, SIGTERM and SIGHUP while an output is being written: the temporary file is removed,
// no output appears, the process dies by the signal ($? = 128 + signal in a shell; the .tmp-PID
// file stayed behind before). An ignored SIGHUP (nohup) stays ignored.
TEST_F(Hostile, SignalsRemoveTemporaryOutputsAndEndTheRunByTheSignal) {
  const std::string vol = synth("n_512x512x128_uint8.raw", "--shape noise --dims 512x512x128");
  const std::string scv = convert(vol, "n.scv");
  for (const int sig : {SIGINT, SIGTERM, SIGHUP}) {
    for (const std::string& command : {"convert " + vol + " --zstd-level 19 -o ", "export " + scv + " -o ",
                                      std::string("synth --shape noise --dims 1024x1024x1024 -o ")}) {
      const std::string out = dir_.file("out-" + std::to_string(sig));
      const pid_t pid = spawn(command + out, dir_.file("log"));
      // Wait for the temporary file (the run is writing), then signal.
      const auto t0 = std::chrono::steady_clock::now();
      bool writing = false;
      while (!writing && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30)) {
        writing = has_temporary(dir_.path());
        if (!writing) std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      int status = 0;
      if (!writing) {  // finished before we saw it: nothing to check for this command
        waitpid(pid, &status, 0);
        ADD_FAILURE() << command << ": no temporary file seen";
        continue;
      }
      kill(pid, sig);
      waitpid(pid, &status, 0);
      // Dies by the signal after cleaning up: a shell's $? is 128 + signal.
      EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == sig) << command << ": " << slurp(dir_.file("log"));
      EXPECT_FALSE(has_temporary(dir_.path())) << command << " signal " << sig;
      EXPECT_FALSE(std::filesystem::exists(out)) << command;
    }
    // render writes its PNG only at the end: a signal while it draws exits 128 + signal with no
    // output (it died by the signal before).
    const std::string png = dir_.file("r.png");
    const pid_t pid = spawn("render " + scv + " -o " + png + " --size 256x256 --frames 100000", dir_.file("log"));
    const auto t0 = std::chrono::steady_clock::now();
    while (slurp(dir_.file("log")).find("device:") == std::string::npos &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30))
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    kill(pid, sig);
    int status = 0;
    waitpid(pid, &status, 0);
    EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == sig) << "render: " << slurp(dir_.file("log"));
    EXPECT_FALSE(std::filesystem::exists(png));
    EXPECT_FALSE(has_temporary(dir_.path()));
  }
  // Started with SIGHUP ignored (nohup): a hang-up does not stop the run.
  const std::string out = dir_.file("nohup.scv");
  const pid_t pid = spawn("convert " + vol + " --zstd-level 19 -o " + out, dir_.file("log"), SIGHUP);
  const auto t0 = std::chrono::steady_clock::now();
  while (!has_temporary(dir_.path()) && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(30))
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  kill(pid, SIGHUP);
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << slurp(dir_.file("log"));
  EXPECT_TRUE(std::filesystem::exists(out));
}

// A full disk: the failure says "No space left on device" and leaves nothing behind. The disk is
// filled so that only the last page of the output does not fit: those bytes are still in stdio's
// buffer when the converter seeks back to write the header, and that seek's flush failed with
// "cannot seek in ...". Needs a small tmpfs, which only root can mount: skipped with the reason
// otherwise.
TEST_F(Hostile, AFullDiskIsReportedAsSuchAndLeavesNothing) {
  const std::string mount_point = dir_.file("small");
  std::filesystem::create_directory(mount_point);
  if (std::system(("mount -t tmpfs -o size=256k tmpfs " + mount_point + " 2>/dev/null").c_str()) != 0)
    GTEST_SKIP() << "cannot mount a 256 KiB tmpfs here (needs root and CAP_SYS_ADMIN)";
  const std::string vol = synth("n_64x64x40_uint8.raw", "--shape noise --dims 64x64x40");
  const uint64_t output_bytes = std::filesystem::file_size(convert(vol, "ref.scv"));
  const uint64_t page = 4096, pages = (output_bytes + page - 1) / page;
  for (const uint64_t free_pages : {pages - 1, pages / 2}) {
    struct statvfs fs {};
    ASSERT_EQ(statvfs(mount_point.c_str(), &fs), 0);
    const uint64_t available = uint64_t(fs.f_bavail) * fs.f_frsize;
    ASSERT_GT(available, free_pages * page);
    {
      std::ofstream filler(mount_point + "/filler", std::ios::binary);
      const std::string zeros(available - free_pages * page, '\0');
      filler.write(zeros.data(), std::streamsize(zeros.size()));
    }
    const Result r = run("convert " + vol + " -o " + mount_point + "/out.scv");
    EXPECT_FALSE(r.signalled);
    EXPECT_EQ(r.exit_code, 1) << free_pages << " free pages: " << r.err;
    EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << free_pages << " free pages: " << r.err;
    std::filesystem::remove(mount_point + "/filler");
    EXPECT_TRUE(std::filesystem::is_empty(mount_point)) << "partial output left";
  }
  std::system(("umount " + mount_point).c_str());
}
