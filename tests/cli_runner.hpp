#pragma once
// Running a command as a user's shell would, for the end-to-end tests: exit status, signal,
// stdout and stderr (captured into files of the test's directory).
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace sparsecast::test_support {

// A file's bytes (binary: voxels compare byte for byte).
inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct CommandResult {
  int exit_code = -1;      // -1 when ended by a signal
  bool signalled = false;
  std::string out, err;
};

// Runs `command` with sh, stdout and stderr into `dir`/stdout and `dir`/stderr (removed after).
inline CommandResult run_shell(const std::string& command, const std::filesystem::path& dir) {
  const std::string out = (dir / "stdout").string(), err = (dir / "stderr").string();
  const int status = std::system((command + " >" + out + " 2>" + err).c_str());
  CommandResult r;
  r.signalled = WIFSIGNALED(status);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return r;
}

// Runs the sparsecast executable (SPARSECAST_EXE, given by CMake) with `args`, `env`
// (VAR=value ...) in front when given, capturing into `dir`.
#ifdef SPARSECAST_EXE
inline CommandResult run_sparsecast(const std::string& args, const std::filesystem::path& dir,
                                    const std::string& env = "") {
  return run_shell((env.empty() ? "" : "env " + env + " ") + std::string(SPARSECAST_EXE) + " " + args, dir);
}

// The channel tests' fixture: three synthetic uint8 volumes of `dims` ("XxYxZ"; shells, blobs and
// noise at `occupancy`) converted into one 3-channel brick file `scv` in `dir`. Returns the first
// failing command's result, or the convert's.
inline CommandResult three_channel_scv(const std::filesystem::path& dir, const std::string& dims,
                                       const std::string& occupancy, const std::string& scv) {
  const char* shapes[] = {"shells", "blobs", "noise"};
  std::string inputs;
  for (const char* shape : shapes) {
    const std::string raw = (dir / (std::string(shape) + "_" + dims + "_uint8.raw")).string();
    CommandResult r = run_sparsecast(std::string("synth --shape ") + shape + " --dims " + dims +
                                         " --type uint8 --occupancy " + occupancy + " -o " + raw,
                                     dir);
    if (r.exit_code != 0) return r;
    inputs += raw + " ";
  }
  return run_sparsecast("convert " + inputs + "-o " + scv, dir);
}
#endif

}  // namespace sparsecast::test_support
