// Issue 28 item 8: `render VOLUME -o out.png` with no table shows the data (core/default_tf.hpp)
// instead of an opaque white silhouette, and a brick file gets the table its raw volume gets.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "cli_runner.hpp"
#include "core/image.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

TEST(DefaultTableCli, TheBonsaiWithNoOptionShowsItsInsideNotAWhiteSilhouette) {
  sparsecast::test_support::TempDir dir;
  const std::string raw = std::string(SPARSECAST_SHARED_DATA) + "/osv_bonsai/osv_bonsai_256x256x256_uint8_from_zfp.raw";
  if (!std::filesystem::exists(raw)) GTEST_SKIP() << raw << " is missing";
  const CommandResult r = run_sparsecast("render " + raw + " --size 128x128 -o " + dir.file("b.png"), dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("transfer function: default"), std::string::npos) << r.out;
  unsigned w = 0, h = 0;
  const auto px = sparsecast::read_png_rgba8(dir.file("b.png"), w, h);
  size_t lit = 0, white = 0;
  std::set<int> greys;
  for (size_t i = 0; i < px.size(); i += 4) {
    if (px[i] <= 10) continue;
    ++lit;
    white += px[i] >= 250;
    greys.insert(px[i]);
  }
  EXPECT_GT(lit, 1000u) << "the bonsai is not visible";
  // The table before drew every lit pixel saturated (an opaque white shape): the rule's grey ramp
  // with low opacity shades the tree (the crown's inside, the trunk, the roots).
  EXPECT_LT(double(white) / double(lit), 0.1) << white << " of " << lit << " lit pixels are white";
  EXPECT_GT(greys.size(), 60u) << "too few grey levels: a silhouette";
}

TEST(DefaultTableCli, ABrickFileGetsTheTableOfItsRawVolume) {
  sparsecast::test_support::TempDir dir;
  auto run = [&](const std::string& args) { return run_sparsecast(args, dir.path()); };
  const std::string raw = dir.file("s_64x48x40_uint16.raw"), scv = dir.file("s.scv");
  ASSERT_EQ(run("synth --shape blobs --dims 64x48x40 --type uint16 --occupancy 0.1 -o " + raw).exit_code, 0);
  ASSERT_EQ(run("convert " + raw + " -o " + scv).exit_code, 0);
  nlohmann::json tables[3];
  const std::string inputs[3] = {raw, scv, scv + " --residency dense"};
  for (int i = 0; i < 3; ++i) {
    const std::string stats = dir.file("s" + std::to_string(i) + ".json");
    const CommandResult r = run("render " + inputs[i] + " --size 64x64 --stats " + stats);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    tables[i] = nlohmann::json::parse(slurp(stats))["scene"]["transfer_function"];
  }
  ASSERT_EQ(tables[0]["points"].size(), 2u) << tables[0].dump();
  EXPECT_GT(tables[0]["points"][0][0].get<double>(), 0.0);  // the background (0) is transparent
  EXPECT_EQ(tables[0], tables[1]) << "sparse brick file: " << tables[1].dump();
  EXPECT_EQ(tables[0], tables[2]) << "dense brick file: " << tables[2].dump();
}

}  // namespace
