// OpenVDB slab source: active bounding box, background for inactive voxels, leaves and tiles.
#include <gtest/gtest.h>
#include <openvdb/openvdb.h>

#include <fstream>

#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

TEST(Vdb, ActiveBoundingBoxLeavesAndTiles) {
  openvdb::initialize();
  test_support::TempDir dir;
  auto grid = openvdb::FloatGrid::create(0.0f);
  grid->setName("density");
  grid->setTransform(openvdb::math::Transform::createLinearTransform(0.5));
  auto acc = grid->getAccessor();
  acc.setValue({3, 4, 5}, 1.5f);
  acc.setValue({20, 9, 7}, -2.0f);
  grid->tree().addTile(1, openvdb::Coord(8, 0, 0), 7.0f, true);  // an active 8^3 tile at (8..15, 0..7, 0..7)
  openvdb::io::File(dir.file("g.vdb")).write({grid});

  auto src = open_slab_source(dir.file("g.vdb"), {});
  EXPECT_EQ(src->info().type, VoxelType::Float32);
  EXPECT_EQ(src->info().dims, (Dims{18, 10, 8}));  // bbox (3..20, 0..9, 0..7)
  EXPECT_EQ(src->info().spacing.x, 0.5);
  std::vector<float> v(src->info().voxel_count());
  src->read_slices(0, 4, reinterpret_cast<uint8_t*>(v.data()));
  src->read_slices(4, 4, reinterpret_cast<uint8_t*>(v.data()) + 18 * 10 * 4 * sizeof(float));
  auto at = [&](int x, int y, int z) { return v[(size_t(z) * 10 + y) * 18 + (x - 3)]; };
  EXPECT_EQ(at(3, 4, 5), 1.5f);
  EXPECT_EQ(at(20, 9, 7), -2.0f);
  EXPECT_EQ(at(8, 0, 0), 7.0f);
  EXPECT_EQ(at(15, 7, 7), 7.0f);
  EXPECT_EQ(at(16, 7, 7), 0.0f);  // background
  EXPECT_EQ(at(4, 4, 5), 0.0f);
  std::ofstream(dir.file("bad.vdb")) << "not a vdb";
  EXPECT_THROW(open_slab_source(dir.file("bad.vdb"), {}), Error);
}

TEST(Vdb, SharedSmokeMatchesItsRawCopy) {
  const std::string root = std::string(SPARSECAST_SOURCE_DIR) + "/../shared/data/cortex_smoke_vdb";
  if (!std::filesystem::exists(root)) GTEST_SKIP() << "shared data not found at " << root;
  auto src = open_slab_source(root + "/smoke.vdb", {});
  ASSERT_EQ(src->info().dims, (Dims{111, 222, 112}));
  std::vector<uint8_t> bytes(src->info().byte_size());
  const size_t slice = bytes.size() / 112;
  for (uint32_t z = 0; z < 112; z += 16) src->read_slices(z, std::min(16u, 112 - z), bytes.data() + slice * z);
  std::ifstream in(root + "/cortex_smoke_vdb_111x222x112_float32.raw", std::ios::binary);
  const std::vector<uint8_t> raw{std::istreambuf_iterator<char>(in), {}};
  EXPECT_EQ(bytes, raw);
}
