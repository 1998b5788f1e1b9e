// Issue 31 item 4: `convert synth:SPEC` generates its volume in the converter's own threads and
// makes the file that `synth` followed by `convert` of the raw file makes, byte for byte but for
// the "source" the metadata records; a bad spec is a usage error of one line (exit 2).
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

namespace {

size_t lines(const std::string& s) { return size_t(std::count(s.begin(), s.end(), '\n')); }

}  // namespace

// The raw file is named so that its "source" ("raw NAME") is exactly as long as the spec: the two
// files then have the same length, and every byte but those of that one string must be equal.
TEST(SynthCli, ConvertOfASynthSpecEqualsSynthThenConvert) {
  struct Case { const char* shape; const char* dims; const char* type; const char* extra; };
  for (const Case& c : {Case{"heart", "96x80x64", "uint8", ""}, Case{"blobs", "64x48x40", "uint16", ":seed=3:occupancy=0.2"}}) {
    sparsecast::test_support::TempDir dir;
    const std::string spec = std::string("synth:") + c.shape + ":" + c.dims + ":" + c.type + c.extra;
    ASSERT_GT(spec.size(), 9u);
    const std::string raw = std::string(spec.size() - 8, 'v') + ".raw";  // "raw " + raw: spec.size() characters
    std::string synth_args = std::string("synth --shape ") + c.shape + " --dims " + c.dims + " --type " + c.type + " -o " +
                             dir.file(raw);
    if (std::string(c.extra).size()) synth_args += " --seed 3 --occupancy 0.2";
    ASSERT_EQ(run_sparsecast(synth_args, dir.path()).exit_code, 0);
    const std::string env = "SOURCE_DATE_EPOCH=0";
    const CommandResult a = sparsecast::test_support::run_shell(
        "cd " + dir.path().string() + " && env " + env + " " + SPARSECAST_EXE + " convert " + raw + " --dims " + c.dims +
            " --type " + c.type + " -o a.scv", dir.path());
    ASSERT_EQ(a.exit_code, 0) << a.err;
    const CommandResult b = run_sparsecast("convert " + spec + " -o " + dir.file("b.scv"), dir.path(), env);
    ASSERT_EQ(b.exit_code, 0) << b.err;
    const std::string fa = slurp(dir.file("a.scv")), fb = slurp(dir.file("b.scv"));
    ASSERT_EQ(fa.size(), fb.size()) << spec;
    const size_t at = fb.find("\"" + spec + "\"");
    ASSERT_NE(at, std::string::npos) << "the metadata names " << spec;
    EXPECT_EQ(fa.substr(at, spec.size() + 2), "\"raw " + raw + "\"");
    EXPECT_TRUE(fa.compare(0, at, fb, 0, at) == 0) << spec << ": the bytes before the source differ";
    EXPECT_TRUE(fa.compare(at + spec.size() + 2, std::string::npos, fb, at + spec.size() + 2, std::string::npos) == 0)
        << spec << ": the bytes after the source differ";
  }
}

TEST(SynthCli, ABadSpecIsOneLineAndExit2) {
  sparsecast::test_support::TempDir dir;
  for (const char* bad : {"synth:heart:64x64", "synth:lung:64x64x64", "synth:heart:64x64x64:uint9",
                          "synth:heart:64x64x64:seed=x"}) {
    const CommandResult r = run_sparsecast(std::string("convert ") + bad + " -o " + dir.file("o.scv"), dir.path());
    EXPECT_EQ(r.exit_code, 2) << bad << ": " << r.err;
    EXPECT_EQ(lines(r.err), 1u) << r.err;
    EXPECT_NE(r.err.find("bad synthetic source"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir.file("o.scv")));
  }
  // A raw input's options do not apply: one line (an error of the input, exit 1).
  const CommandResult r = run_sparsecast("convert synth:heart:64x64x64 --dims 64x64x64 -o " + dir.file("o.scv"), dir.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("--dims and --type are for raw inputs"), std::string::npos) << r.err;
  EXPECT_TRUE(std::filesystem::is_empty(dir.path())) << "nothing written";
}
