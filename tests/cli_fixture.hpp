#pragma once
// The fixture of the command's end-to-end tests (test_cli.cpp, test_scene_cli.cpp): sparsecast
// run as a user's shell runs it (cli_runner.hpp), in a directory of the test's own, and the
// checks of a clean failure (exit 1 or 2, no signal, one line on stderr).
#include <gtest/gtest.h>

#include <algorithm>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace sparsecast::test_support::cli {

class Cli : public ::testing::Test {
 protected:
  CommandResult run(const std::string& args) { return run_env("", args); }
  CommandResult run_env(const std::string& env, const std::string& args) { return run_sparsecast(args, dir_.path(), env); }
  // A bad-input run: exit 1 or 2, no signal, and exactly one line on stderr that says "error".
  void expect_clean_failure(const std::string& args) {
    const CommandResult r = run(args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << args << " -> " << r.exit_code;
    EXPECT_NE(r.err.find("error"), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
  }
  void expect_clean_failure_env(const std::string& env, const std::string& args, const std::string& message) {
    const CommandResult r = run_env(env, args);
    EXPECT_FALSE(r.signalled) << args;
    EXPECT_EQ(r.exit_code, 1) << env << " " << args << ": " << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
  std::string synth(const std::string& name, const std::string& args) {
    const std::string path = dir_.file(name);
    const CommandResult r = run("synth -o " + path + " " + args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return path;
  }
  TempDir dir_;
};

}  // namespace sparsecast::test_support::cli
