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

// Runs `script` (Python source) with `args` as sys.argv[1:]; ADD_FAILUREs with its stderr unless
// it exits 0. Returns whether it did.
inline bool run_python(const std::string& script, const std::vector<std::string>& args) {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string stem = (dir / ("sparsecast-fixture-" + std::to_string(::getpid()))).string();
  {
    std::ofstream(stem + ".py") << script;
  }
  std::string cmd = fixture_python() + " " + shell_quote(stem + ".py");
  for (const auto& a : args) cmd += " " + shell_quote(a);
  cmd += " 2>" + shell_quote(stem + ".err");
  const int status = std::system(cmd.c_str());
  const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
  if (!ok) {
    std::ifstream err(stem + ".err");
    const std::string message((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
    ADD_FAILURE() << "fixture script failed: " << message;
  }
  std::filesystem::remove(stem + ".py");
  std::filesystem::remove(stem + ".err");
  return ok;
}

}  // namespace sparsecast::test_support
