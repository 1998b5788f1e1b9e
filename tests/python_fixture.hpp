#pragma once
// Fixtures written by the Python libraries that users' files come from (tifffile, nibabel, zarr):
// a reader is tested against the writer people use, not only against our own idea of the format.
// Debian's python3 is /usr/bin/python3 (a pyenv or venv first on PATH may lack the modules).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "test_helpers.hpp"

namespace sparsecast::test_support {

inline std::string fixture_python() {
  return std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
}

inline std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// "" when python and every module import; else why not (the reason a test prints when it skips).
inline std::string python_missing(const std::vector<std::string>& modules) {
  std::string imports;
  for (const auto& m : modules) imports += (imports.empty() ? "import " : ", ") + m;
  const std::string cmd = fixture_python() + " -c " + shell_quote(imports) + " >/dev/null 2>&1";
  if (std::system(cmd.c_str()) == 0) return "";
  return fixture_python() + " cannot import " + imports.substr(7) + " (tools/setup.sh installs them)";
}

// Runs `script` (Python source) with `args` as sys.argv[1:]. Returns "" where it exits 0, else
// why not (its stderr).
inline std::string python_error(const std::string& script, const std::vector<std::string>& args) {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string stem = (dir / ("sparsecast-fixture-" + std::to_string(::getpid()))).string();
  {
    std::ofstream(stem + ".py") << script;
  }
  std::string cmd = fixture_python() + " " + shell_quote(stem + ".py");
  for (const auto& a : args) cmd += " " + shell_quote(a);
  cmd += " 2>" + shell_quote(stem + ".err");
  const int status = std::system(cmd.c_str());
  std::string message;
  if (!(WIFEXITED(status) && WEXITSTATUS(status) == 0)) {
    std::ifstream err(stem + ".err");
    message.assign((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
    if (message.empty()) message = "exit status " + std::to_string(status);
  }
  std::filesystem::remove(stem + ".py");
  std::filesystem::remove(stem + ".err");
  return message;
}

// The same from a test: ADD_FAILUREs with the script's stderr unless it exits 0. Returns whether
// it did. (Not from SetUpTestSuite: a failure there leaves the suite's tests reported as skipped,
// so PythonFixtureSuite keeps the message for SetUp instead.)
inline bool run_python(const std::string& script, const std::vector<std::string>& args) {
  const std::string error = python_error(script, args);
  if (!error.empty()) ADD_FAILURE() << "fixture script failed: " << error;
  return error.empty();
}

// A suite whose fixtures one Python script writes once, into a folder its tests share: each test
// skips (with the reason) where Python or a module is missing, and fails where the script failed.
// `Suite` (the deriving class) gives every suite its own folder.
template <class Suite>
class PythonFixtureSuite : public ::testing::Test {
 protected:
  // From SetUpTestSuite: `script` run with the folder as sys.argv[1], once `modules` import.
  // Returns whether the fixtures are there (false: skipped or failed, said by SetUp).
  static bool write_fixtures(const std::string& script, const std::vector<std::string>& modules) {
    dir_ = new TempDir();
    skip_ = python_missing(modules);
    if (!skip_.empty()) return false;
    const std::string error = python_error(script, {dir_->path().string()});
    if (!error.empty()) failed_ = "the fixture script failed: " + error;
    return error.empty();
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  void SetUp() override {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    ASSERT_TRUE(failed_.empty()) << failed_;
  }
  static std::string at(const std::string& name) { return dir_->file(name); }
  static inline TempDir* dir_ = nullptr;
  static inline std::string skip_, failed_;
};

}  // namespace sparsecast::test_support
