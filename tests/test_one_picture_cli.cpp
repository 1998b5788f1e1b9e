// One picture per volume (issue 26, item 7): at full residency the default render of a brick
// file equals, bit for bit, the default render of the raw volume it was converted from, and
// --stats names the filter and skipping mode the frames ran. On lavapipe a dense R8 image was
// filtered with 8-bit fixed-point weights and the sparse images in float (see the linear
// sampler in render/ray_cast_pass.cpp), so the two pictures differed (d667d7e: 1,411 and 794 of
// the 25,600 pixels of these two views differ, both runs reporting filter linear).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "cli_runner.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::CommandResult;
using sparsecast::test_support::run_sparsecast;
using sparsecast::test_support::slurp;

// The MRI head's raw volume and its brick file (converted in SetUp); render_pair renders both
// with the same options into raw.png / scv.png and reads their --stats.
class OnePicture : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(raw_)) << raw_;
    ASSERT_EQ(run("convert " + raw_ + " -o " + scv_).exit_code, 0);
  }
  CommandResult run(const std::string& args) { return run_sparsecast(args, dir_.path()); }
  void render_pair(const std::string& options, nlohmann::json& raw_stats, nlohmann::json& scv_stats) {
    const CommandResult a = run("render " + raw_ + options + " -o " + dir_.file("raw.png") + " --stats " + dir_.file("raw.json"));
    ASSERT_EQ(a.exit_code, 0) << a.err;
    const CommandResult b = run("render " + scv_ + options + " -o " + dir_.file("scv.png") + " --stats " + dir_.file("scv.json"));
    ASSERT_EQ(b.exit_code, 0) << b.err;
    raw_stats = nlohmann::json::parse(slurp(dir_.file("raw.json")));
    scv_stats = nlohmann::json::parse(slurp(dir_.file("scv.json")));
  }
  bool same_pictures() const { return slurp(dir_.file("raw.png")) == slurp(dir_.file("scv.png")); }

  sparsecast::test_support::TempDir dir_;
  const std::string raw_ =
      std::string(SPARSECAST_SHARED_DATA) + "/niivue_chris_t1_mri/niivue_chris_t1_mri_188x256x190_uint8.raw";
  const std::string scv_ = dir_.file("mri.scv");
};

TEST_F(OnePicture, ABrickFileAtFullResidencyDrawsTheRawVolumesPictureBitForBit) {
  for (const std::string view : {"--view +z", "--eye 300,-200,400"}) {
    nlohmann::json ja, jb;
    ASSERT_NO_FATAL_FAILURE(render_pair(" --tf ramp:40:150 --size 160x160 " + view, ja, jb));
    ASSERT_EQ(ja["residency"], "dense");
    ASSERT_EQ(jb["residency"], "sparse") << "the brick file must stream (a device with sparse residency)";
    ASSERT_EQ(jb["bricks_missing"], 0) << "full residency: every needed brick resident";
    ASSERT_EQ(jb["blocks_drawn_coarser"], 0) << "no block drawn from a stand-in";
    // The filter that ran is named, and it is the same rule for both volumes.
    EXPECT_EQ(ja["filter"], jb["filter"]);
    EXPECT_TRUE(ja["filter"] == "linear" || ja["filter"] == "exact") << ja["filter"];
    EXPECT_TRUE(jb["ess"].is_string());
    EXPECT_TRUE(same_pictures())
        << view << ": the raw volume's default picture and its brick file's differ (filter " << ja["filter"] << ", ess "
        << ja["ess"] << " and " << jb["ess"] << ")";
  }
}

// The exact filter (issue 31 item 1): the raw volume's render reads its neighbour texels on a CPU
// device (--stats: four times the volume's bytes), the brick file's its sparse images' eight
// texels; the two pictures are the same, bit for bit, and the linear default keeps no copy.
TEST_F(OnePicture, TheExactFiltersNeighbourTexelsDrawTheBrickFilesPicture) {
  nlohmann::json ja, jb;
  ASSERT_NO_FATAL_FAILURE(render_pair(" --tf ramp:20:1000 --size 160x160 --eye 300,-200,400 --filter exact", ja, jb));
  ASSERT_EQ(ja["filter"], "exact");
  ASSERT_EQ(jb["filter"], "exact");
  ASSERT_EQ(jb["bricks_missing"], 0);
  if (ja["device"].get<std::string>().find("llvmpipe") != std::string::npos)
    EXPECT_EQ(ja["bytes_neighbour_texels"].get<uint64_t>(), 4 * ja["bytes_dense"].get<uint64_t>());
  else
    std::printf("[ skipped ] the neighbour texels' size: %s is not a CPU device\n", ja["device"].get<std::string>().c_str());
  EXPECT_TRUE(same_pictures()) << "the exact filter's picture from neighbour texels differs from the brick file's";
  const CommandResult c = run("render " + raw_ + " --tf ramp:20:1000 --size 32x32 -o " + dir_.file("lin.png") + " --stats " +
                              dir_.file("lin.json"));
  ASSERT_EQ(c.exit_code, 0) << c.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(dir_.file("lin.json")))["bytes_neighbour_texels"], 0);
}

}  // namespace
