// Sparse residency on the GPU (issue 5): a brick file in a sparse partially-resident image
// renders the same pixels as the dense upload, binds only needed bricks, follows a transfer-
// function change by binding and unbinding exactly the difference, and stays within a budget.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>

#include "convert/brick_converter.hpp"
#include "core/camera.hpp"
#include "util/error.hpp"
#include "maps/residency.hpp"
#include "gpu_test_support.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"
#include "stream/sparse_volume.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class Sparse : public GpuTest {
 protected:
  void SetUp() override {
    if (!shared_context().has_sparse()) GTEST_SKIP() << "the Vulkan device has no sparse 3D residency";
  }
};

std::string convert(const TempDir& dir, const DenseVolume& v, const std::string& stem) {
  const std::string raw = dir.file(stem + "_" + format_dims(v.info.dims) + "_" +
                                   std::string(voxel_type_name(v.info.type)) + ".raw");
  std::ofstream(raw, std::ios::binary).write(reinterpret_cast<const char*>(v.data.data()), std::streamsize(v.data.size()));
  const std::string path = dir.file(stem + ".scv");
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, path, {});
  return path;
}

// The table mapping over the file's own value range (its header), as the app uses by default.
ValueMapping file_mapping(const ScvReader& reader) {
  const auto& h = reader.header();
  return make_value_mapping(h.type, h.value_min, h.value_max, shader::kLutSize);
}

// The bricks a transfer function needs, from the file's block summaries alone.
// The bricks that level 0's blocks of 4^3 occupied under `prefix` (a skip rule's table prefix)
// need, with `apron` voxels of apron.
std::vector<uint8_t> needed_for(const ScvReader& reader, const ValueMapping& mapping, const std::vector<uint32_t>& prefix,
                                uint32_t apron = 1) {
  const Dims dims = reader.header().dims;
  return needed_bricks(occupancy_map(reader.read_block_ranges(0, mapping), prefix), make_block_grid(dims, 4),
                       make_brick_grid(dims, reader.header().brick), apron);
}
// ... occupied by the table's opacity (every blend mode but minip and iso).
std::vector<uint8_t> needed_for(const ScvReader& reader, const ValueMapping& mapping, const std::vector<float>& lut) {
  return needed_for(reader, mapping, opacity_prefix(lut));
}

// The largest channel difference of two float images, and how many channels differ by more than
// `tolerance` (all four, alpha included).
std::pair<double, size_t> channels_over(const ImageRGBA& a, const ImageRGBA& b, double tolerance) {
  double max_diff = 0;
  size_t over = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) {
    const double d = std::fabs(double(a.pixels[i]) - b.pixels[i]);
    max_diff = std::max(max_diff, d);
    over += d > tolerance;
  }
  return {max_diff, over};
}

size_t count(const std::vector<uint8_t>& mask) { return size_t(std::count(mask.begin(), mask.end(), uint8_t(1))); }

ImageRGBA render(VolumeRenderer& r, const DenseVolume& v, EssMode ess, unsigned size = 96) {
  RenderSettings s = settings(size, size);
  s.ess = ess;
  return r.render(make_view_rays(default_view(v.info.extent()), v.info.spacing, s.width, s.height), s);
}

}  // namespace

TEST_F(Sparse, RendersTheSamePixelsAsTheDenseUploadForEveryType) {
  TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
    const DenseVolume v = synth(SynthShape::Blobs, {150, 70, 45}, type, 0.08);
    const ScvReader reader(convert(dir, v, "s" + std::to_string(int(type))));
    const auto& h = reader.header();
    const auto mapping = file_mapping(reader);
    const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
    const auto needed = needed_for(reader, mapping, lut);
    ASSERT_GT(count(needed), 0u);
    for (auto [block, direct] : {std::pair{4u, true}, {4u, false}, {8u, true}}) {
      VolumeRenderer dense(shared_context()), sparse(shared_context());
      dense.upload_volume(v, mapping, block);
      dense.set_lut(lut);
      sparse.set_options({.direct_upload = direct});  // both upload paths must give the same texels
      SparseVolume residency(sparse, reader);
      const ResidencyStats stats = residency.upload(0, mapping, block, needed);
      EXPECT_EQ(stats.direct, sparse.level(0).direct_upload());
      if (direct && !stats.direct) std::printf("note: the direct-upload probe failed here; the copy path ran\n");
      if (!direct) {
        EXPECT_FALSE(stats.direct);
      }
      sparse.set_lut(lut);
      EXPECT_EQ(stats.bricks_bound, count(needed));
      EXPECT_EQ(residency.resident_bytes(), count(needed) * sparse.level(0).page_bytes());
      for (EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
        const ImageRGBA a = render(dense, v, ess), b = render(sparse, v, ess);
        EXPECT_EQ(a.pixels, b.pixels) << voxel_type_name(type) << " B=" << block << " ess=" << int(ess)
                                      << (stats.direct ? " direct" : " copy");
      }
      EXPECT_THROW(render(sparse, v, EssMode::None), Error);  // would read unbound pages
    }
  }
}

TEST_F(Sparse, TransferFunctionChangeBindsAndUnbindsExactlyTheDifference) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Shells, {200, 100, 70}, VoxelType::UInt8);
  const ScvReader reader(convert(dir, v, "tf"));
  const auto mapping = file_mapping(reader);
  const auto lut_a = build_lut(TransferFunction::ramp(200, 255), mapping, shader::kLutSize);
  const auto lut_b = build_lut(TransferFunction::ramp(60, 120), mapping, shader::kLutSize);
  const auto needed_a = needed_for(reader, mapping, lut_a), needed_b = needed_for(reader, mapping, lut_b);
  size_t only_a = 0, only_b = 0;
  for (size_t i = 0; i < needed_a.size(); ++i) only_a += needed_a[i] && !needed_b[i], only_b += needed_b[i] && !needed_a[i];
  ASSERT_GT(only_a + only_b, 0u) << "the two transfer functions must need different bricks";

  VolumeRenderer sparse(shared_context()), dense(shared_context());
  SparseVolume residency(sparse, reader);
  residency.upload(0, mapping, 4, needed_a);
  sparse.set_lut(lut_a);
  const ResidencyStats change = residency.update(0, needed_b);
  sparse.set_lut(lut_b);
  EXPECT_EQ(change.bricks_bound, only_b);
  EXPECT_EQ(change.bricks_unbound, only_a);
  EXPECT_EQ(residency.drawn().resident, needed_b);
  EXPECT_EQ(residency.resident_bytes(), count(needed_b) * sparse.level(0).page_bytes());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut_b);
  EXPECT_EQ(render(dense, v, EssMode::Chebyshev).pixels, render(sparse, v, EssMode::Chebyshev).pixels);
  const ResidencyStats none = residency.update(0, needed_b);  // no change: nothing to do
  EXPECT_EQ(none.bricks_bound + none.bricks_unbound, 0u);
}

TEST_F(Sparse, ABudgetBelowTheNeededSetIsNeverExceeded) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Shells, {256, 128, 96}, VoxelType::UInt8);
  const ScvReader reader(convert(dir, v, "budget"));
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(TransferFunction::ramp(60, 255), mapping, shader::kLutSize);
  const auto needed = needed_for(reader, mapping, lut);
  const BrickGrid bricks = make_brick_grid(reader.header().dims, reader.header().brick);
  const uint64_t page = 64 * 1024, budget = (count(needed) / 2) * page + page / 2;
  const Camera camera = default_view(v.info.extent());
  const ResidencyPlan plan = plan_residency(needed, bricks, page, budget, camera.eye);
  EXPECT_LE(plan.bytes_resident, budget);
  EXPECT_GT(plan.bricks_missing, 0u);
  VolumeRenderer sparse(shared_context());
  SparseVolume residency(sparse, reader);
  residency.upload(0, mapping, 4, plan.resident);
  sparse.set_lut(lut);
  EXPECT_EQ(sparse.level(0).page_bytes(), page);
  EXPECT_LE(residency.resident_bytes(), budget);
  const ImageRGBA image = render(sparse, v, EssMode::Chebyshev);
  EXPECT_EQ(image.width, 96u);  // renders; the missing bricks' blocks are skipped as empty
}

// Under a transfer function that sees low values, a brick whose own blocks are all transparent
// is still needed where an occupied block's apron reaches into it: an unbound page reads as 0,
// which this function would show. Removing the apron rule turns this test red.
TEST_F(Sparse, BricksReachedOnlyByAnApronAreResident) {
  TempDir dir;
  DenseVolume v;
  v.info.dims = {128, 32, 32};
  v.data.assign(v.info.byte_size(), 30);
  for (uint32_t z = 8; z < 24; ++z)
    for (uint32_t y = 8; y < 24; ++y)
      for (uint32_t x = 56; x < 62; ++x) v.data[(size_t(z) * 32 + y) * 128 + x] = 0;
  const ScvReader reader(convert(dir, v, "apron"));
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  TransferFunction tf;
  tf.points = {{0, {1, 1, 1, 0.9}}, {18, {1, 1, 1, 0.9}}, {22, {0, 0, 0, 0}}, {255, {0, 0, 0, 0}}};
  const auto lut = build_lut(tf, mapping, shader::kLutSize);
  const auto needed = needed_for(reader, mapping, lut);
  const BrickGrid bricks = make_brick_grid(v.info.dims, reader.header().brick);
  EXPECT_EQ(needed[bricks.index(1, 0, 0)], 1) << "block 15's apron (x = 64) lies in brick 1";
  VolumeRenderer dense(shared_context()), sparse(shared_context());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut);
  SparseVolume(sparse, reader).upload(0, mapping, 4, needed);
  sparse.set_lut(lut);
  Camera camera;
  camera.eye = {63.7, -40, 16};  // looking along +y through x = 63.7: the footprint reads x = 64
  camera.at = {63.7, 16, 16};
  camera.up = {0, 0, 1};
  camera.ortho = true;
  camera.ortho_height = 40;
  RenderSettings s = settings(64, 64);
  s.ess = EssMode::Chebyshev;
  const ViewRays rays = make_view_rays(camera, v.info.spacing, s.width, s.height);
  EXPECT_EQ(dense.render(rays, s).pixels, sparse.render(rays, s).pixels);
}

// A per-image limit forces the level into several sparse images along z (one slice of overlap):
// pixels equal the dense upload for views that cross every image boundary, and the overlap
// pages are counted in the resident bytes.
TEST_F(Sparse, SplitIntoSeveralImagesRendersTheSamePixels) {
  TempDir dir;
  for (auto type : {VoxelType::UInt8, VoxelType::Float32}) {
    const DenseVolume v = synth(SynthShape::Shells, {150, 70, 200}, type);
    const ScvReader reader(convert(dir, v, "split" + std::to_string(int(type))));
    const auto& h = reader.header();
    const auto mapping = file_mapping(reader);
    const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
    const auto needed = needed_for(reader, mapping, lut);
    const BrickGrid bricks = make_brick_grid(h.dims, h.brick);
    const uint64_t page = 65536, layer = uint64_t(bricks.count[0]) * bricks.count[1] * page;
    const VolumeSplit split = plan_split(bricks, page, 3 * layer, 4096, shader::kMaxVolumeImages);
    ASSERT_TRUE(split.possible) << split.why_not;
    ASSERT_GE(split.images, 3u);
    EXPECT_EQ(split.slab_depth, 2 * h.brick[2]);
    EXPECT_FALSE(plan_split(bricks, page, layer, 4096, 8).possible);  // no room for the overlap
    const auto cost = split_page_cost(bricks, split);
    uint64_t pages = 0;
    for (size_t i = 0; i < needed.size(); ++i) pages += needed[i] * cost[i];

    VolumeRenderer dense(shared_context()), sparse(shared_context());
    dense.upload_volume(v, mapping, 4);
    dense.set_lut(lut);
    sparse.set_options({.direct_upload = type == VoxelType::UInt8});  // float32 through the copy path
    SparseVolume residency(sparse, reader);
    residency.upload(0, mapping, 4, needed, split);
    sparse.set_lut(lut);
    EXPECT_EQ(sparse.level(0).images(), split.images);
    EXPECT_EQ(residency.resident_bytes(), pages * page);
    EXPECT_LT(residency.resident_bytes(), split.images * 3 * layer);
    RenderSettings s = settings(80, 80);
    s.ess = EssMode::Chebyshev;
    for (const char* view : {"+x", "-y", "+z"}) {
      const ViewRays rays = make_view_rays(axis_view(view, v.info.extent(), s.width, s.height), v.info.spacing,
                                           s.width, s.height);
      EXPECT_EQ(dense.render(rays, s).pixels, sparse.render(rays, s).pixels) << voxel_type_name(type) << " " << view;
    }
    EXPECT_EQ(render(dense, v, EssMode::Block).pixels, render(sparse, v, EssMode::Block).pixels);
  }
}

// Over budget, a coarser level stands in for the fine bricks left out: resident bytes (fine and
// coarse) stay within the budget, and the image equals the multi-resolution reference (the CPU
// oracle sampling the coarse level exactly where the LOD map says) within the oracle tolerance.
TEST_F(Sparse, CoarserLevelStandsInForBricksOverBudget) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Shells, {192, 96, 96}, VoxelType::UInt8);
  const ScvReader reader(convert(dir, v, "multires"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  const auto needed = needed_for(reader, mapping, lut);
  const BrickGrid fine = make_brick_grid(h.dims, h.brick), coarse = make_brick_grid(reader.levels()[1].dims, h.brick);
  const BlockGrid grid = make_block_grid(h.dims, 4);
  const uint64_t page = 65536;
  const uint64_t budget = (count(needed) * 6 / 10) * page;
  const Camera camera = default_view(v.info.extent());
  const MultiResolution plan = plan_multires(
      needed, fine, std::vector<uint8_t>(fine.brick_count(), 1), grid, reader.read_block_ranges(1, mapping),
      make_block_grid(coarse.dims, 4), coarse, 0.5, opacity_prefix(lut), page, budget, camera.eye);
  EXPECT_GT(plan.fine.bricks_missing, 0u);
  EXPECT_GT(plan.coarse_bricks, 0u);
  EXPECT_LE(plan.fine.bytes_resident + plan.coarse_bytes, budget);

  VolumeRenderer sparse(shared_context()), holes(shared_context());
  const CoarseStandIn stand_in{1, plan.coarse_resident};
  SparseVolume residency(sparse, reader);
  residency.upload(0, mapping, 4, plan.fine.resident, {true, 0, 1, {}}, &stand_in);
  sparse.set_lut(lut);
  EXPECT_TRUE(residency.multires());
  EXPECT_LE(residency.resident_bytes(), budget);
  EXPECT_EQ(residency.resident_bytes(), plan.fine.bytes_resident + plan.coarse_bytes);
  const auto& lod = residency.lod_map();
  const size_t substituted = size_t(std::count(lod.begin(), lod.end(), uint8_t(1)));
  EXPECT_GT(substituted, 0u);
  EXPECT_LT(substituted, lod.size());
  SparseVolume(holes, reader).upload(0, mapping, 4, plan.fine.resident);
  holes.set_lut(lut);

  RenderSettings s = settings(64, 64);
  s.ess = EssMode::Chebyshev;
  const ViewRays rays = make_view_rays(camera, v.info.spacing, s.width, s.height);
  const ImageRGBA gpu = sparse.render(rays, s);
  const DenseVolume level1 = reader.read_level(1);
  const ReferenceStandIn reference_stand_in{&level1, &lod, 4, grid.map, 0.5};
  const ImageRGBA cpu = reference_render(v, lut, mapping, rays, s, &reference_stand_in).image;
  const auto [max_diff, over] = channels_over(gpu, cpu, 2.0 / 255);
  std::printf("multi-resolution vs reference: max |gpu - cpu| = %.2e, %zu of %zu channels over 2/255; %zu of %zu blocks coarse\n",
              max_diff, over, gpu.pixels.size(), substituted, lod.size());
  EXPECT_EQ(over, 0u);
  EXPECT_NE(gpu.pixels, holes.render(rays, s).pixels) << "the stand-in must fill the holes";
}

// Shading reads the field at +-1 voxel, 2 voxels beyond a sample's block (the effect apron): the
// sparse image must still hold every texel that a visible sample reads, so shaded sparse frames
// equal shaded dense frames bit for bit, with every effect at once.
TEST_F(Sparse, ShadedScenesRenderTheSamePixelsAsDense) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Blobs, {150, 70, 45}, VoxelType::UInt16, 0.01, 11);
  const ScvReader reader(convert(dir, v, "shaded"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  RenderSettings s = settings(96, 96);
  s.effects.shading = s.effects.gradient_opacity = s.effects.jitter = true;
  s.effects.gradient_points = {{0, 0.3}, {2000, 1}};
  const uint32_t apron = s.effects.apron_voxels();
  ASSERT_EQ(apron, shader::kEffectApronVoxels);
  const auto needed = needed_for(reader, mapping, opacity_prefix(lut), apron);
  ASSERT_GT(count(needed), 0u);
  ASSERT_LT(count(needed), needed.size()) << "some bricks must stay out, or the test proves nothing";
  VolumeRenderer dense(shared_context()), sparse(shared_context());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut);
  SparseVolume residency(sparse, reader);
  residency.set_apron(apron);
  residency.upload(0, mapping, 4, needed);
  sparse.set_lut(lut);
  for (EssMode ess : {EssMode::Block, EssMode::Chebyshev}) {
    s.ess = ess;
    const ViewRays rays = make_view_rays(default_view(v.info.extent()), v.info.spacing, s.width, s.height);
    EXPECT_EQ(dense.render(rays, s).pixels, sparse.render(rays, s).pixels) << "ess=" << int(ess);
  }
  // An upload planned for the plain footprint must not be used for gradient effects.
  VolumeRenderer narrow(shared_context());
  SparseVolume(narrow, reader).upload(0, mapping, 4, needed);
  narrow.set_lut(lut);
  EXPECT_THROW(narrow.render(make_view_rays(default_view(v.info.extent()), v.info.spacing, 96, 96), s), Error);
}

// Over budget with gradient effects: a coarse sample takes its differences on the coarse level
// (+-1 coarse voxel), so the plan keeps one more coarse voxel of footprint (SampleApron) and the
// fine blocks the 2-voxel effect apron. The frame equals the multi-resolution reference with
// the same effects (the oracle sampling and differentiating level 1 where the LOD map says).
TEST_F(Sparse, CoarseStandInWithShadingMatchesTheReference) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Shells, {192, 96, 96}, VoxelType::UInt8);
  const ScvReader reader(convert(dir, v, "multires_shaded"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  RenderSettings s = settings(64, 64);
  s.ess = EssMode::Chebyshev;
  s.effects.shading = s.effects.gradient_opacity = true;
  s.effects.gradient_points = {{0, 0.3}, {40, 1}};
  const SampleApron apron{s.effects.apron_voxels()};
  const BrickGrid fine = make_brick_grid(h.dims, h.brick), coarse = make_brick_grid(reader.levels()[1].dims, h.brick);
  const BlockGrid grid = make_block_grid(h.dims, 4);
  const auto ranges = reader.read_block_ranges(0, mapping);
  const auto needed = needed_bricks(occupancy_map(ranges, opacity_prefix(lut)), grid, fine, apron.fine);
  const uint64_t page = 65536, budget = (count(needed) * 6 / 10) * page;
  const Camera camera = default_view(v.info.extent());
  const MultiResolution plan = plan_multires(
      needed, fine, std::vector<uint8_t>(fine.brick_count(), 1), grid, reader.read_block_ranges(1, mapping),
      make_block_grid(coarse.dims, 4), coarse, 0.5, opacity_prefix(lut), page, budget, camera.eye, nullptr, apron);
  const MultiResolution narrow = plan_multires(
      needed, fine, std::vector<uint8_t>(fine.brick_count(), 1), grid, reader.read_block_ranges(1, mapping),
      make_block_grid(coarse.dims, 4), coarse, 0.5, opacity_prefix(lut), page, budget, camera.eye);
  EXPECT_GT(plan.fine.bricks_missing, 0u);
  EXPECT_GE(plan.coarse_bricks, narrow.coarse_bricks) << "the wider coarse footprint can only add bricks";
  EXPECT_LE(plan.fine.bytes_resident + plan.coarse_bytes, budget);

  VolumeRenderer sparse(shared_context());
  SparseVolume residency(sparse, reader);
  residency.set_apron(apron.fine);
  const CoarseStandIn stand_in{1, plan.coarse_resident};
  residency.upload(0, mapping, 4, plan.fine.resident, {true, 0, 1, {}}, &stand_in);
  sparse.set_lut(lut);
  const auto& lod = residency.lod_map();
  const size_t substituted = size_t(std::count(lod.begin(), lod.end(), uint8_t(1)));
  EXPECT_GT(substituted, 0u);
  const ViewRays rays = make_view_rays(camera, v.info.spacing, s.width, s.height);
  const ImageRGBA gpu = sparse.render(rays, s);
  const DenseVolume level1 = reader.read_level(1);
  const ReferenceStandIn reference_stand_in{&level1, &lod, 4, grid.map, 0.5};
  const ImageRGBA cpu = reference_render(v, lut, mapping, rays, s, &reference_stand_in).image;
  const auto [max_diff, over] = channels_over(gpu, cpu, 2.0 / 255);
  std::printf("shaded multi-resolution vs reference: max |gpu - cpu| = %.2e, %zu of %zu channels over 2/255; %zu blocks coarse\n",
              max_diff, over, gpu.pixels.size(), substituted);
  EXPECT_EQ(over, 0u);
  // The effects did something here, or the comparison would prove little.
  RenderSettings flat = s;
  flat.effects = {};
  EXPECT_NE(gpu.pixels, sparse.render(rays, flat).pixels);
}

// One renderer, two brick files one after the other (a viewer opening the next volume): the
// second upload starts from a clean slate (its skip maps made for its own grid), and renders the
// pixels of a renderer that only ever saw it.
TEST_F(Sparse, ASecondBrickFileOnTheSameRendererRendersAsAFreshOne) {
  TempDir dir;
  const DenseVolume a = synth(SynthShape::Blobs, {150, 70, 45}, VoxelType::UInt8, 0.08);
  const DenseVolume b = synth(SynthShape::Shells, {90, 84, 70}, VoxelType::UInt8);
  const ScvReader ra(convert(dir, a, "a")), rb(convert(dir, b, "b"));
  const auto ma = file_mapping(ra), mb = file_mapping(rb);
  const auto la = build_lut(colourful(ra.header().value_min, ra.header().value_max), ma, shader::kLutSize);
  const auto lb = build_lut(colourful(rb.header().value_min, rb.header().value_max), mb, shader::kLutSize);
  VolumeRenderer reused(shared_context()), fresh(shared_context());
  SparseVolume(reused, ra).upload(0, ma, 4, needed_for(ra, ma, la));
  reused.set_lut(la);
  render(reused, a, EssMode::Chebyshev);
  const auto nb = needed_for(rb, mb, lb);
  EXPECT_EQ(SparseVolume(reused, rb).upload(0, mb, 4, nb).bricks_bound, count(nb));
  reused.set_lut(lb);
  SparseVolume(fresh, rb).upload(0, mb, 4, nb);
  fresh.set_lut(lb);
  for (EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic})
    EXPECT_EQ(render(reused, b, ess).pixels, render(fresh, b, ess).pixels) << int(ess);
}

// The blend modes (test_blend.cpp) streamed: a brick file's sparse images give the dense bits.
TEST_F(Sparse, EveryBlendModeDrawsTheDenseVolumesBits) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Blobs, {150, 70, 45}, VoxelType::UInt8, 0.08);
  const ScvReader reader(convert(dir, v, "blend"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  VolumeRenderer dense(shared_context()), sparse(shared_context());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut);
  SparseVolume residency(sparse, reader);
  residency.upload(0, mapping, 4, needed_for(reader, mapping, lut));
  sparse.set_lut(lut);
  for (const BlendMode mode : {BlendMode::Mip, BlendMode::Average, BlendMode::Additive, BlendMode::MinIp}) {
    RenderSettings s = settings(96, 64);
    s.blend = mode;
    const ViewRays rays = make_view_rays(default_view(v.info.extent()), v.info.spacing, s.width, s.height);
    s.ess = EssMode::None;
    const ImageRGBA want = dense.render(rays, s);
    for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
      s.ess = ess;
      EXPECT_EQ(want.pixels, sparse.render(rays, s).pixels) << blend_mode_name(mode) << " streamed with " << ess_mode_name(ess);
    }
  }
}

// Iso streamed: the bricks a surface needs (blocks whose range reaches within a table entry of
// the value, SkipRule::AtLeast, with the 2-voxel gradient apron) give the dense volume's bits
// (--ess none), with and without a clip; the midpoints in blocks left out are decided unread.
TEST_F(Sparse, AnIsosurfaceStreamedDrawsTheDenseVolumesBits) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Blobs, {150, 70, 45}, VoxelType::UInt16, 0.01, 11);
  const ScvReader reader(convert(dir, v, "iso"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  RenderSettings s = settings(96, 64);
  s.blend = BlendMode::Iso;
  s.iso_value = h.value_min + 0.5 * (h.value_max - h.value_min);
  s.effects.shading = true;
  const uint32_t apron = s.effects.apron_voxels();
  const auto needed = needed_for(reader, mapping, skip_prefix(lut, skip_rule(s, mapping)), apron);
  ASSERT_GT(count(needed), 0u);
  ASSERT_LT(count(needed), needed.size()) << "some bricks must stay out, or the test proves nothing";
  VolumeRenderer dense(shared_context()), sparse(shared_context());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut);
  SparseVolume residency(sparse, reader);
  residency.set_apron(apron);
  residency.upload(0, mapping, 4, needed);
  sparse.set_lut(lut);
  const Vec3 e = v.info.extent();
  Clip clip;
  clip.box = ClipBox{{{0.1731 * e.x, 0.8123 * e.x}, {-1.0, 0.7713 * e.y}, {0.0917 * e.z, 2 * e.z}}};
  for (const Clip& c : {Clip{}, clip})
    for (const double sampling : {1.0, 0.25}) {  // 0.25: midpoints in blocks left out
      s.clip = c;
      s.sampling = sampling;
      const ViewRays rays = make_view_rays(default_view(e), v.info.spacing, s.width, s.height);
      s.ess = EssMode::None;
      const ImageRGBA want = dense.render(rays, s);
      for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
        s.ess = ess;
        EXPECT_EQ(want.pixels, sparse.render(rays, s).pixels)
            << "iso streamed with " << ess_mode_name(ess) << (c.any() ? ", clipped" : "") << ", sampling " << sampling;
      }
    }
}

// Clipping (test_clip.cpp) streamed: under a clip box and planes, a brick file's sparse images
// draw the dense volume's bits (--ess none) in every blend mode and skipping mode. The needed
// bricks are the transfer function's, as without a clip (conservative: the clip cuts samples,
// never adds any).
TEST_F(Sparse, AClippedBrickFileDrawsTheDenseVolumesBits) {
  TempDir dir;
  const DenseVolume v = synth(SynthShape::Blobs, {150, 70, 45}, VoxelType::UInt8, 0.08);
  const ScvReader reader(convert(dir, v, "clip"));
  const auto& h = reader.header();
  const auto mapping = file_mapping(reader);
  const auto lut = build_lut(colourful(h.value_min, h.value_max), mapping, shader::kLutSize);
  VolumeRenderer dense(shared_context()), sparse(shared_context());
  dense.upload_volume(v, mapping, 4);
  dense.set_lut(lut);
  SparseVolume residency(sparse, reader);
  residency.upload(0, mapping, 4, needed_for(reader, mapping, lut));
  sparse.set_lut(lut);
  const Vec3 e = v.info.extent();
  Clip clip;
  clip.box = ClipBox{{{0.1731 * e.x, 0.8123 * e.x}, {-1.0, 0.7713 * e.y}, {0.0917 * e.z, 2 * e.z}}};
  clip.planes = {{e * 0.4411, {0.3, -1.0, 0.2}}};
  for (const BlendMode mode : {BlendMode::Composite, BlendMode::Mip, BlendMode::Average, BlendMode::Additive}) {
    RenderSettings s = settings(96, 64);
    s.blend = mode;
    s.clip = clip;
    const ViewRays rays = make_view_rays(default_view(e), v.info.spacing, s.width, s.height);
    s.ess = EssMode::None;
    const ImageRGBA want = dense.render(rays, s);
    RenderSettings whole = s;
    whole.clip = {};
    EXPECT_NE(want.pixels, dense.render(rays, whole).pixels) << "the clip cut nothing";
    for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
      s.ess = ess;
      EXPECT_EQ(want.pixels, sparse.render(rays, s).pixels)
          << blend_mode_name(mode) << " clipped, streamed with " << ess_mode_name(ess);
    }
  }
}

// The page pool's slots (issue 31): a run of neighbouring pages takes neighbouring slots of one
// block, continues a bound neighbour's slots where they are free, and freed slots are given out
// again as whole runs. No device.
TEST(PageSlots, RunsOfNeighbouringPagesTakeNeighbouringSlots) {
  gpu::PageSlots slots;
  ASSERT_EQ(slots.add_block(8), 0);  // slots 0-7
  ASSERT_EQ(slots.add_block(4), 8);  // slots 8-11
  std::vector<int32_t> a, b, c, d, e;
  slots.take_run(3, -1, -1, a);  // the smallest free run that holds 3: the second block
  EXPECT_EQ(a, (std::vector<int32_t>{8, 9, 10}));
  EXPECT_FALSE(slots.adjacent(7, 8)) << "slots of two blocks are not neighbours in memory";
  // Continues slot 10 (11 is free), the rest from the smallest run that holds it.
  slots.take_run(2, a.back(), -1, b);
  EXPECT_EQ(b, (std::vector<int32_t>{11, 0}));
  slots.take_run(5, -1, -1, c);
  EXPECT_EQ(c, (std::vector<int32_t>{1, 2, 3, 4, 5}));
  // Free 2-4 and 6-7: a run that ends right before the page bound at slot 5 joins it from below,
  // though 6-7 fits it more closely.
  for (int32_t s : {2, 3, 4}) slots.release(s);
  slots.take_run(2, -1, 5, d);
  EXPECT_EQ(d, (std::vector<int32_t>{3, 4}));
  // Freed slots merge into one run again, given out whole.
  for (int32_t s : {0, 1, 3, 4, 5}) slots.release(s);
  EXPECT_EQ(slots.free_slots(), 8u);
  slots.take_run(8, -1, -1, e);
  EXPECT_EQ(e, (std::vector<int32_t>{0, 1, 2, 3, 4, 5, 6, 7}));
  EXPECT_EQ(slots.free_slots(), 0u);
  EXPECT_THROW(slots.release(20), Error);
}

// Lavapipe's mappings follow the model (SparseImage::mappings): pages bound in scattered order
// and in several batches end in one mapping per run of neighbouring pages (and one per gap), and
// unbinding leaves none behind; /proc/self/maps is counted around each step.
TEST_F(Sparse, NeighbouringPagesShareOneMappingOnLavapipe) {
  gpu::Context& context = shared_context();
  if (!context.is_lavapipe() || gpu::process_memory_mappings() == 0)
    GTEST_SKIP() << "lavapipe's mappings are what this counts (device " << context.device_name() << ")";
  const uint64_t before = gpu::process_memory_mappings();
  gpu::SparseImage image(context, VK_FORMAT_R8_UNORM, {64 * 16, 32 * 4, 32 * 2}, VK_IMAGE_USAGE_SAMPLED_BIT);
  ASSERT_EQ(image.page_shape().width, 64u);
  ASSERT_TRUE(image.home_memory()) << "lavapipe's memory did not pass SparseImage::try_home's check";
  EXPECT_EQ(image.mappings(), 1u);
  // Two runs of 40 pages in the linear page order (x fastest), bound scattered over 3 batches:
  // 5 mappings (gap, run, gap, run, gap), where a page on its own would take 2.
  std::vector<gpu::SparseImage::Page> run;
  for (uint32_t i = 10; i < 50; ++i) run.push_back({i % 16, i / 16 % 4, i / 64});
  for (uint32_t i = 70; i < 110; ++i) run.push_back({i % 16, i / 16 % 4, i / 64});
  std::vector<gpu::SparseImage::Page> batch[3];
  for (size_t k = 0; k < run.size(); ++k) batch[k % 3].push_back(run[(k * 37) % run.size()]);
  for (auto& b : batch) image.bind(b);
  EXPECT_EQ(image.resident_pages(), 80u);
  EXPECT_EQ(image.pool_bytes(), 80u * image.page_bytes());
  EXPECT_EQ(image.mappings(), 5u);
  // The image's mappings and its memory's one host mapping, and a few of the process's own.
  const uint64_t slack = 16;  // lavapipe's first sparse bind maps some of its own (measured: 10)
  EXPECT_LE(gpu::process_memory_mappings(), before + image.mappings() + 1 + slack);
  // Unbound pages stay in their run's mapping (their memory freed), bound again likewise.
  image.unbind({run.begin() + 10, run.begin() + 20});
  image.unbind({run.begin(), run.begin() + 40});
  EXPECT_EQ(image.resident_pages(), 40u);
  EXPECT_EQ(image.pool_bytes(), 40u * image.page_bytes());
  image.bind({run.begin() + 5, run.begin() + 15});
  EXPECT_EQ(image.mappings(), 5u);
  EXPECT_LE(gpu::process_memory_mappings(), before + image.mappings() + 1 + slack);
}
