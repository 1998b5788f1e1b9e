// Outputs and run-time bounds end to end (issue 27): every output path gets one rule (a regular
// file temporary + rename; a character device, a FIFO or "-" written in place; anything else
// refused by name), every write is checked, an input is never its own output, counts the user
// gives are bounded, and text that goes into JSON is UTF-8. Device nodes are made with mknod in
// the test's own directory (never the system's /dev/null or /dev/full).
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

namespace fs = std::filesystem;
using Result = sparsecast::test_support::CommandResult;
using sparsecast::test_support::slurp;

// SPARSECAST_TEST_EXE runs these tests against another build (the one before the fixes).
std::string exe() {
  const char* other = std::getenv("SPARSECAST_TEST_EXE");
  return other && *other ? other : SPARSECAST_EXE;
}

class Outputs : public ::testing::Test {
 protected:
  void SetUp() override {
    vol_ = dir_.file("s_40x32x24_uint8.raw");
    ASSERT_EQ(run("synth --shape shells --dims 40x32x24 -o " + vol_).exit_code, 0);
  }
  Result run(const std::string& args) { return sparsecast::test_support::run_shell(exe() + " " + args, dir_.path()); }
  // A character device node `major`,`minor` under the test's directory (1,3 is null; 1,7 full).
  std::string node(const std::string& name, unsigned major, unsigned minor) {
    const std::string path = dir_.file(name);
    EXPECT_EQ(::mknod(path.c_str(), S_IFCHR | 0666, makedev(major, minor)), 0) << path << ": " << std::strerror(errno);
    return path;
  }
  static bool is_char_device(const std::string& path, unsigned major, unsigned minor) {
    struct stat st {};
    return ::lstat(path.c_str(), &st) == 0 && S_ISCHR(st.st_mode) && st.st_rdev == makedev(major, minor);
  }
  void expect_clean_failure(const std::string& args, const std::string& words) {
    const Result r = run(args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code << ": " << r.err;
    // One error line, the last (a render names its device on stderr first).
    const size_t error = r.err.find("sparsecast: error: ");
    EXPECT_NE(error, std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(error, r.err.rfind("sparsecast: error: ")) << r.err;
    EXPECT_EQ(r.err.find('\n', error), r.err.size() - 1) << r.err;
    EXPECT_NE(r.err.find(words, error), std::string::npos) << args << ": expected '" << words << "' in: " << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
  }
  std::string convert(const std::string& name) {
    const std::string scv = dir_.file(name);
    EXPECT_EQ(run("convert " + vol_ + " -o " + scv).exit_code, 0);
    return scv;
  }
  sparsecast::test_support::TempDir dir_;
  std::string vol_;
};

TEST_F(Outputs, ACharacterDeviceStaysADeviceForEveryCommandThatWrites) {
  const std::string null = node("null", 1, 3), scv = convert("s.scv");
  const std::string common = " --size 24x20 --tf ramp:60:255";
  Result r = run("render " + vol_ + common + " -o " + null + " --stats " + null);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = run("synth --dims 16x16x16 -o " + null);  // no --force needed: a stream is never replaced
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = run("convert " + vol_ + " -o " + null);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = run("export " + scv + " -o " + null);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = run("bench " + vol_ + " --size 16x16 --frames 1 --json " + null);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(is_char_device(null, 1, 3)) << "the device node was replaced";
  EXPECT_FALSE(fs::exists(null + ".tmp-" + std::to_string(::getpid())));
  for (const auto& entry : fs::directory_iterator(dir_.path()))  // no temporary left next to it
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();
  // An OME-Zarr store is a directory: a device there is refused by name, and left alone.
  expect_clean_failure("export " + scv + " -o " + null + " --format ome-zarr --force", "is a character device");
  EXPECT_TRUE(is_char_device(null, 1, 3));
}

TEST_F(Outputs, AFifoAndStdoutGetTheBytesOfTheFile) {
  const std::string common = " --size 24x20 --tf ramp:60:255", png = dir_.file("file.png");
  ASSERT_EQ(run("render " + vol_ + common + " -o " + png).exit_code, 0);
  const std::string fifo = dir_.file("fifo"), got = dir_.file("got.png");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  // A reader first (the writer waits for one, a while), then the render into the FIFO.
  Result r = sparsecast::test_support::run_shell(
      "(timeout 60 cat " + fifo + " > " + got + " & " + exe() + " render " + vol_ + common + " -o " + fifo + "; s=$?; wait; exit $s)",
      dir_.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  struct stat st {};
  ASSERT_EQ(::lstat(fifo.c_str(), &st), 0);
  EXPECT_TRUE(S_ISFIFO(st.st_mode)) << "the FIFO was replaced";
  EXPECT_EQ(slurp(got), slurp(png));
  // "-": the PNG alone on stdout (the "wrote" line goes to stderr).
  r = run("render " + vol_ + common + " -o -");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, slurp(png));
  EXPECT_NE(r.err.find("wrote -"), std::string::npos) << r.err;
  expect_clean_failure("render " + vol_ + common + " -o - --stats -", "only one output can be '-'");
  // No reader at all: refused after the stated wait, not a hang.
  const auto t0 = std::chrono::steady_clock::now();
  expect_clean_failure("render " + vol_ + common + " -o " + fifo, "a FIFO with no reader");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 30.0);
  // A .scv is written header last: a FIFO cannot take it.
  expect_clean_failure("convert " + vol_ + " -o " + fifo, "needs a file");
}

TEST_F(Outputs, AFullDeviceIsAFailedWriteAndStaysADevice) {
  const std::string full = node("full", 1, 7), common = " --size 24x20 --tf ramp:60:255";
  // The stats JSON is a few KB: stdio buffers it whole, so only the final flush sees ENOSPC.
  expect_clean_failure("render " + vol_ + common + " --stats " + full, "No space left on device");
  expect_clean_failure("render " + vol_ + common + " -o " + full, "No space left on device");
  expect_clean_failure("synth --dims 16x16x16 -o " + full, "No space left on device");
  EXPECT_TRUE(is_char_device(full, 1, 7));
}

TEST_F(Outputs, ADirectoryOrASocketIsRefusedByName) {
  fs::create_directories(dir_.file("d"));
  expect_clean_failure("render " + vol_ + " --size 16x16 -o " + dir_.file("d"), "is a directory");
  ASSERT_EQ(sparsecast::test_support::run_shell("python3 -c \"import socket; socket.socket(socket.AF_UNIX).bind('" + dir_.file("sock") + "')\"", dir_.path()).exit_code, 0);
  expect_clean_failure("synth --dims 16x16x16 -o " + dir_.file("sock"), "is a socket");
  EXPECT_FALSE(fs::is_regular_file(dir_.file("sock")));
}

TEST_F(Outputs, AnInputIsNeverItsOwnOutputForceOrNot) {
  const std::string scv = convert("x.scv");
  const std::string before = slurp(scv);
  expect_clean_failure("export " + scv + " -o " + scv + " --force", "is the input");
  ASSERT_EQ(::link(scv.c_str(), dir_.file("hard.scv").c_str()), 0);
  expect_clean_failure("export " + scv + " -o " + dir_.file("hard.scv") + " --force", "is the input");
  fs::create_symlink(vol_, dir_.file("link.raw"));
  expect_clean_failure("convert " + dir_.file("link.raw") + " -o " + vol_ + " --force", "is the input");
  expect_clean_failure("render " + vol_ + " --size 16x16 --stats " + dir_.file("link.raw"), "is the input");
  // An output directory that holds the input: replacing it would delete what is read.
  fs::create_directories(dir_.file("d.zarr"));
  fs::copy_file(scv, dir_.file("d.zarr/in.scv"));
  expect_clean_failure("export " + dir_.file("d.zarr/in.scv") + " -o " + dir_.file("d.zarr") + " --force", "holds the input");
  EXPECT_TRUE(fs::exists(dir_.file("d.zarr/in.scv")));
  EXPECT_EQ(slurp(scv), before);
  EXPECT_EQ(slurp(dir_.file("d.zarr/in.scv")), before);
}

TEST_F(Outputs, TextThatIsNotUtf8IsRefusedByItsOption) {
  const std::string scv = convert("x.scv");
  expect_clean_failure("export " + scv + " -o " + dir_.file("o.zarr") + " --name \"$(printf '\\377\\376')\"",
                       "--name is not UTF-8");
  EXPECT_FALSE(fs::exists(dir_.file("o.zarr")));
  expect_clean_failure("bench " + vol_ + " --size 16x16 --frames 1 --label \"$(printf '\\377')\"", "--label is not UTF-8");
  // A file name that is not UTF-8: the stats JSON holds U+FFFD for the bad byte (it failed after
  // the render with an internal error); convert, which records the path in the .scv, refuses it.
  const std::string odd = dir_.file("x\xff_40x32x24_uint8.raw");
  fs::copy_file(vol_, odd);
  const Result r = run("render '" + odd + "' --size 16x16 --stats " + dir_.file("st.json"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(slurp(dir_.file("st.json")).find("x\xef\xbf\xbd_40x32x24"), std::string::npos);
  expect_clean_failure("convert '" + odd + "' -o " + dir_.file("o.scv"), "is not UTF-8 text");
}

TEST_F(Outputs, CountsAreBoundedAndFramesCostNoMemoryEach) {
  const std::string common = " --size 16x16 --tf ramp:60:255";
  expect_clean_failure("render " + vol_ + common + " --frames 100001", "--frames 100001 is more than the maximum 100000");
  expect_clean_failure("bench " + vol_ + common + " --frames 100001", "--frames 100001 is more than the maximum");
  const std::string scv = convert("s.scv");
  expect_clean_failure("render " + scv + common + " --progressive 1000001", "--progressive 1000001 is more than");
  expect_clean_failure("stream " + scv + common + " --frames 100001", "--frames 100001 is more than");
  for (const char* slice : {"inf", "nan", "0", "1001"})
    expect_clean_failure("stream " + scv + common + " --frames 4 --views 2 --tf-changes 1 --slice-ms " + std::string(slice), "--slice-ms");
  // Peak RSS with 50 and with 1,600 timed frames: the recorded commands of all frames in one
  // command buffer (14 KiB a frame) made it 22 MB more; batches keep it within one batch's.
  auto peak = [&](const std::string& frames) {
    const Result r = run("render " + vol_ + common + " --frames " + frames + " --stats " + dir_.file("f.json"));
    EXPECT_EQ(r.exit_code, 0) << r.err;
    const auto j = nlohmann::json::parse(slurp(dir_.file("f.json")));
    EXPECT_EQ(j["frame_ms"].size(), std::stoul(frames));
    return j["host_memory"]["VmHWM_bytes"].get<double>();
  };
  const double few = peak("50"), many = peak("1600");
  EXPECT_LT(many - few, 8e6) << "peak RSS grew from " << few << " to " << many << " bytes";
}

}  // namespace
