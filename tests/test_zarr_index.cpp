// The in-place index's build (convert/zarr_index.cpp): level 0 and the coarser levels of the store
// are indexed on two threads at once, appending to one file; every level of the index (the
// external levels' voxels read back through the store, the levels computed into it, the block
// summaries and the brick ranges) must equal the brick file that the store was exported from.
#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "convert/brick_converter.hpp"
#include "convert/zarr_index.hpp"
#include "convert/zarr_writer.hpp"
#include "core/synth.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;

namespace {

std::string convert_dense(const test_support::TempDir& dir, const DenseVolume& v) {
  const std::string raw = dir.file("v_" + format_dims(v.info.dims) + "_" + std::string(voxel_type_name(v.info.type)) + ".raw");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  const std::string scv = dir.file("v.scv");
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, scv, {});
  return scv;
}

void expect_same_levels(const ScvReader& got, const ScvReader& want) {
  ASSERT_EQ(got.levels().size(), want.levels().size());
  EXPECT_EQ(got.header().value_min, want.header().value_min);
  EXPECT_EQ(got.header().value_max, want.header().value_max);
  for (uint32_t l = 0; l < want.levels().size(); ++l) {
    SCOPED_TRACE("level " + std::to_string(l));
    EXPECT_TRUE(got.read_level(l).data == want.read_level(l).data);
    EXPECT_TRUE(got.read_block_summaries(l) == want.read_block_summaries(l));
    const auto& a = got.bricks(l);
    const auto& b = want.bricks(l);
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].min, b[i].min) << "brick " << i;
      EXPECT_EQ(a[i].max, b[i].max) << "brick " << i;
    }
  }
}

}  // namespace

// 3 of the file's levels exported: levels 1 and 2 are indexed beside level 0, and the levels
// below 2 are computed from level 2 on that second thread.
TEST(ZarrIndexBuild, CoarseLevelsIndexedBesideLevelZeroEqualTheBrickFile) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Heart, {256, 192, 320}, VoxelType::UInt8);
  const ScvReader ref(convert_dense(dir, v));
  ASSERT_GE(ref.levels().size(), 4u);
  ZarrExportOptions o;
  o.max_levels = 3;
  o.name = "t";
  const std::string store = dir.file("t.zarr");
  export_ome_zarr(ref, store, o);
  const IndexBuild b = build_zarr_index(store, dir.file("t.index.scv"), false);
  EXPECT_EQ(b.external_levels, 3u);
  EXPECT_EQ(b.levels, ref.levels().size());
  const ScvReader index(dir.file("t.index.scv"));
  EXPECT_TRUE(index.is_in_place());
  expect_same_levels(index, ref);
}

// Built again, the index's levels are the same (the two threads' appends interleave differently
// from run to run; each entry's offset is where its bytes went).
TEST(ZarrIndexBuild, RebuiltIndexReadsTheSame) {
  test_support::TempDir dir;
  const DenseVolume v = test_support::synth(SynthShape::Heart, {192, 256, 192}, VoxelType::UInt16);
  const ScvReader ref(convert_dense(dir, v));
  ZarrExportOptions o;
  o.max_levels = 2;
  o.name = "t";
  const std::string store = dir.file("t.zarr");
  export_ome_zarr(ref, store, o);
  for (int k = 0; k < 3; ++k) {
    const std::string path = dir.file("i" + std::to_string(k) + ".scv");
    build_zarr_index(store, path, false);
    expect_same_levels(ScvReader(path), ref);
  }
}
