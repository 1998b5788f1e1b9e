// Empty-space skipping: the maps it reads, and the promise that skipping never changes a bit of
// the image. Every case renders with --ess none, block and chebyshev and demands bit-identical
// float images; the none image is also compared with the CPU oracle.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

#include "maps/block_grid.hpp"
#include "gpu_test_support.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/skip_maps.hpp"
#include "render/volume_renderer.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

struct Scene {
  DenseVolume volume;
  TransferFunction tf;
  ViewRays rays;
  RenderSettings settings;
  unsigned block = 4;
};

struct ModeRun {
  ImageRGBA image;
  FrameCounters counters;
};

// Renders every mode, checks bit identity, sample-count ordering and the oracle.
void expect_exact(const Scene& sc, const std::string& name, bool check_oracle = true) {
  const auto [lo, hi] = value_range(sc.volume);
  const auto mapping = make_value_mapping(sc.volume.info.type, lo, hi, shader::kLutSize);
  const auto lut = build_lut(sc.tf, mapping, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.set_options({.cell_skipping = true});
  renderer.upload_volume(sc.volume, mapping, sc.block);
  renderer.set_lut(lut);
  ModeRun runs[4];
  const EssMode modes[4] = {EssMode::None, EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic};
  for (int m = 0; m < 4; ++m) {
    RenderSettings s = sc.settings;
    s.ess = modes[m];
    runs[m].image = renderer.render(sc.rays, s);
    runs[m].counters = renderer.count(sc.rays, s);
  }
  const size_t bytes = runs[0].image.pixels.size() * sizeof(float);
  for (int m = 1; m < 4; ++m)
    EXPECT_EQ(std::memcmp(runs[0].image.pixels.data(), runs[m].image.pixels.data(), bytes), 0)
        << name << ": " << ess_mode_name(modes[m]) << " ESS changed the image (max 8-bit diff "
        << max_diff_8bit(runs[0].image, runs[m].image) << ")";
  // Every skipping mode samples exactly the samples in occupied blocks. (Anisotropic boxes hold
  // the cubes' blocks ahead of the ray, so it usually reads the map less often, but a longer leap
  // may land in a cell with a shorter one: not asserted.)
  EXPECT_EQ(runs[3].counters.volume_samples, runs[2].counters.volume_samples) << name;
  const auto& none = runs[0].counters;
  const auto& block = runs[1].counters;
  const auto& cheb = runs[2].counters;
  // Both skipping modes enter sampling at the same first sample of each occupied block.
  EXPECT_EQ(cheb.volume_samples, block.volume_samples) << name;
  EXPECT_LE(block.volume_samples, none.volume_samples) << name;
  EXPECT_LE(cheb.map_samples, block.map_samples) << name;
  EXPECT_EQ(none.map_samples, 0u) << name;
  if (check_oracle) {
    // The skipping variants read the map at every block they enter and sample only occupied
    // blocks: the oracle's count of samples in occupied blocks (CPU occupancy, double-precision
    // positions) is what they take, to within the rare ray whose float and double positions fall
    // on either side of a block face.
    const BlockGrid grid = make_block_grid(sc.volume.info.dims, sc.block);
    const auto occupancy = occupancy_map(compute_block_ranges(sc.volume, grid, mapping), opacity_prefix(lut));
    const ReferenceOccupancy occ{&occupancy, sc.block, grid.map};
    const auto ref = reference_render(sc.volume, lut, mapping, sc.rays, sc.settings, nullptr, &occ);
    EXPECT_LE(max_diff_8bit(runs[0].image, ref.image), 2) << name;
    EXPECT_NEAR(double(cheb.volume_samples), double(ref.samples_in_occupied),
                0.005 * double(ref.samples_in_occupied) + 8) << name << ": samples outside occupied blocks";
  }
  // Cell skipping (dense integer volumes with B = 4): samples in transparent cells are stepped
  // over unfetched, with the same bits, in the exact mode and with the device's linear filter.
  uint64_t cell_samples = 0;
  if (renderer.cells().available() && sc.block == 4) {
    for (const Filter filter : {Filter::Exact, Filter::Linear}) {
      if (filter == Filter::Linear && !renderer.filters_linearly(sc.volume.info.type)) continue;
      RenderSettings s = sc.settings;
      s.filter = filter;
      const ImageRGBA plain = filter == Filter::Exact ? runs[0].image : renderer.render(sc.rays, s);
      for (const EssMode mode : {EssMode::Chebyshev, EssMode::Anisotropic}) {
        s.ess = mode;
        s.cells = CellSkipping::On;
        const ImageRGBA cells = renderer.render(sc.rays, s);
        EXPECT_EQ(std::memcmp(plain.pixels.data(), cells.pixels.data(), bytes), 0)
            << name << ": cell skipping changed the " << filter_name(filter) << " image with " << ess_mode_name(mode)
            << " ESS (max 8-bit diff " << max_diff_8bit(plain, cells) << ")";
        const FrameCounters c = renderer.count(sc.rays, s);
        EXPECT_LE(c.volume_samples, cheb.volume_samples) << name;
        if (filter == Filter::Exact && mode == EssMode::Chebyshev) cell_samples = c.volume_samples;
      }
    }
  }
  std::printf("[ ess ] %-34s samples none %8llu block %8llu cheb %8llu cells %8llu | map block %7llu cheb %7llu\n",
              name.c_str(), (unsigned long long)none.volume_samples,
              (unsigned long long)block.volume_samples, (unsigned long long)cheb.volume_samples,
              (unsigned long long)cell_samples, (unsigned long long)block.map_samples, (unsigned long long)cheb.map_samples);
}

// A volume of zeros with `count` random voxels set to the maximum.
DenseVolume sparse_points(Dims dims, double probability, uint64_t seed) {
  DenseVolume v;
  v.info.dims = dims;
  v.data.assign(v.info.byte_size(), 0);
  std::mt19937_64 rng(seed);
  for (auto& b : v.data)
    if (double(rng() >> 11) * 0x1.0p-53 < probability) b = 255;
  v.data[0] = v.data[0];  // value range needs one non-zero voxel only when probability > 0
  return v;
}

class Ess : public GpuTest {};

}  // namespace

TEST_F(Ess, OccupancyAndDistanceMapsMatchCpuAndBruteForce) {
  struct MapCase { Dims dims; double p; unsigned block; };
  const MapCase cases[] = {{{37, 29, 23}, 0.002, 4}, {{64, 64, 64}, 0.0002, 4},
                           {{9, 130, 17}, 0.01, 4},  {{50, 40, 70}, 0.001, 8},
                           {{80, 33, 49}, 0.0005, 16}, {{31, 31, 31}, 0.0, 4},
                           {{24, 24, 24}, 1.0, 4},   {{3, 2, 1}, 0.5, 4},
                           {{37, 29, 23}, 0.002, 1}, {{45, 30, 17}, 0.001, 2}, {{3, 2, 1}, 0.5, 1}};
  int index = 0;
  for (const auto& c : cases) {
    DenseVolume v = sparse_points(c.dims, c.p, 7 + index);
    const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
    const auto lut = build_lut(TransferFunction::ramp(128, 255), mapping, shader::kLutSize);
    // Both builders (the device passes and the host sweeps) give the defined maps.
    std::vector<uint8_t> occupancy;
    for (const MapBuilder builder : {MapBuilder::Device, MapBuilder::Host}) {
      VolumeRenderer renderer(shared_context());
      renderer.set_options({.map_builder = builder});
      EXPECT_EQ(renderer.maps().builds_on_host(), builder == MapBuilder::Host);
      renderer.upload_volume(v, mapping, c.block);
      renderer.set_lut(lut);
      occupancy = renderer.maps().read_occupancy();
      EXPECT_EQ(occupancy, occupancy_map(compute_block_ranges(v, renderer.grid(), mapping), opacity_prefix(lut))) << index;
      EXPECT_EQ(renderer.maps().read_distance(), chebyshev_distance_brute_force(occupancy, renderer.grid().map))
          << "case " << index << (builder == MapBuilder::Host ? " host" : " device");
    }
    const size_t occupied = std::count(occupancy.begin(), occupancy.end(), 0);
    if (c.p == 0.0) {
      EXPECT_EQ(occupied, 0u);
    }
    if (c.p == 1.0) {
      EXPECT_EQ(occupied, occupancy.size());
    }
    ++index;
  }
}

TEST_F(Ess, SingleOccupiedBlockAndDistancesBeyond255) {
  // 1100 x 4 x 8 voxels: 275 x 1 x 2 blocks; one bright voxel in block 0. Distances grow to 274
  // and are clamped at 255; the apron makes no neighbour occupied (voxel 1 is inside block 0).
  DenseVolume v;
  v.info.dims = {1100, 4, 8};
  v.data.assign(v.info.byte_size(), 0);
  v.data[1 + 4 * 1100 * 1] = 255;  // x = 1, y = 0, z = 1
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  const auto lut = build_lut(TransferFunction::ramp(128, 255), mapping, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping, 4);
  renderer.set_lut(lut);
  const auto distance = renderer.maps().read_distance();
  ASSERT_EQ(distance.size(), 275u * 2u);
  EXPECT_EQ(distance[0], 0);
  EXPECT_EQ(distance[275], 1);        // block (0, 0, 1)
  EXPECT_EQ(distance[100], 100);
  EXPECT_EQ(distance[274], 255);      // 274 clamped
  EXPECT_EQ(distance, chebyshev_distance_brute_force(renderer.maps().read_occupancy(), renderer.grid().map));
}

TEST_F(Ess, BitIdenticalOnRandomVolumesTransferFunctionsAndCameras) {
  std::mt19937_64 rng(2024);
  auto uniform = [&](double a, double b) { return a + (b - a) * (double(rng() >> 11) * 0x1.0p-53); };
  const SynthShape shapes[] = {SynthShape::Blobs, SynthShape::Noise, SynthShape::Shells};
  const VoxelType types[] = {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Float32, VoxelType::Int16};
  const unsigned blocks[] = {4, 1, 8, 2, 16};
  for (int trial = 0; trial < 10; ++trial) {
    Scene sc;
    const Dims dims{uint32_t(uniform(20, 70)), uint32_t(uniform(20, 70)), uint32_t(uniform(20, 70))};
    sc.volume = synth(shapes[trial % 3], dims, types[trial % 4], uniform(0.02, 0.3), 100 + trial);
    const auto [lo, hi] = value_range(sc.volume);
    const double a = uniform(0.1, 0.6), b = uniform(a + 0.05, 1.0);
    sc.tf = trial % 2 ? colourful(lo, hi) : TransferFunction::ramp(lo + a * (hi - lo), lo + b * (hi - lo));
    sc.block = blocks[trial % 5];
    sc.settings = settings(48, 40, uniform(0.5, 3.0), trial % 2 == 0);
    const Vec3 extent = sc.volume.info.extent();
    const Vec3 centre = extent * 0.5;
    const Vec3 dir = normalize(Vec3{uniform(-1, 1), uniform(-1, 1), uniform(-1, 1)});
    if (trial % 3 == 2) {
      sc.rays = make_view_rays(axis_view(trial % 2 ? "-y" : "+x", extent, 48, 40), {1, 1, 1}, 48, 40);
    } else {
      const double distance = trial % 3 == 0 ? 2.5 * length(extent) : 0.2 * length(extent);
      sc.rays = perspective(centre + dir * distance, centre, {0, 0, 1}, 50, 48, 40);
    }
    expect_exact(sc, "random_" + std::to_string(trial));
  }
}

TEST_F(Ess, HardCaseSignedZeroAndDenormalDirections) {
  Scene sc;
  sc.volume = synth(SynthShape::Blobs, {40, 36, 32}, VoxelType::UInt8, 0.1, 5);
  sc.tf = colourful(0, 255);
  sc.settings = settings(40, 36, 1.0, false);
  const Camera base = axis_view("+z", sc.volume.info.extent(), 40, 36);
  for (const Vec3 forward : {Vec3{0.0, 0.0, 1.0}, Vec3{-0.0, -0.0, 1.0}, Vec3{1e-40, -1e-40, 1.0},
                             Vec3{-0.0, 1e-39, -1.0}}) {
    sc.rays = make_view_rays(base, {1, 1, 1}, 40, 36);
    sc.rays.forward = forward;
    if (forward.z < 0) sc.rays.eye.z = 40;  // look back from behind the volume
    expect_exact(sc, "signed_zero_denormal");
  }
}

TEST_F(Ess, HardCaseRaysOnBlockBoundariesAndGrazing) {
  Scene sc;
  sc.volume = synth(SynthShape::Noise, {32, 32, 32}, VoxelType::UInt8, 0.1, 9);
  sc.tf = TransferFunction::ramp(150, 255);
  sc.settings = settings(64, 64, 1.0, false);
  // Ortho height 64 over 64 pixels: ray centres at x = -16 + 0.5 + k... shifted so that many lie
  // exactly on block boundaries (multiples of 4) and on the box faces x = 0 and x = 32.
  Camera cam = axis_view("+z", sc.volume.info.extent(), 64, 64);
  cam.ortho_height = 64;
  sc.rays = make_view_rays(cam, {1, 1, 1}, 64, 64);
  sc.rays.eye = sc.rays.eye + Vec3{-0.5, -0.5, 0};  // pixel centres now at integer x and y
  expect_exact(sc, "block_boundary_rays");
  // Perspective camera sitting exactly on a block corner inside the volume.
  sc.rays = perspective({16, 16, 16}, {30, 27, 31}, {0, 0, 1}, 90, 64, 64);
  expect_exact(sc, "eye_on_block_corner");
  // Rays grazing the edge x = 32, y = 0 of the box and passing corners: short segments, n <= 1.
  sc.rays = perspective({60, -28, 16}, {32, 0, 16}, {0, 0, 1}, 8, 64, 64);
  expect_exact(sc, "grazing_edge");
  sc.rays = perspective({-20, -20, -20}, {0, 0, 0}, {0, 0, 1}, 6, 64, 64);
  expect_exact(sc, "grazing_corner");
}

TEST_F(Ess, HardCaseCameraInsideAnOccupiedBlock) {
  Scene sc;
  sc.volume = synth(SynthShape::Shells, {48, 48, 48}, VoxelType::UInt8);
  sc.tf = TransferFunction::ramp(20, 255);
  sc.settings = settings(48, 48, 1.5, true);
  // The innermost shell passes radius 0.3 * 24 = 7.2 from the centre: stand in it.
  sc.rays = perspective({24 + 7.2, 24, 24}, {48, 40, 30}, {0, 0, 1}, 80, 48, 48);
  expect_exact(sc, "inside_occupied_block");
  sc.rays = perspective({24, 24, 24}, {0, 10, 5}, {0, 0, 1}, 80, 48, 48);
  expect_exact(sc, "inside_empty_centre");
}

TEST_F(Ess, HardCaseTinyAndUndividedVolumes) {
  Scene sc;
  sc.volume = synth(SynthShape::Noise, {1, 1, 1}, VoxelType::UInt8);
  sc.volume.data[0] = 200;
  sc.tf = TransferFunction::ramp(0, 255);
  sc.settings = settings(16, 16, 1.0, false);
  sc.rays = perspective({3, 2.5, -2}, {0.5, 0.5, 0.5}, {0, 1, 0}, 40, 16, 16);
  expect_exact(sc, "one_voxel");
  sc.volume = synth(SynthShape::Blobs, {37, 29, 23}, VoxelType::UInt16, 0.2);
  sc.tf = colourful(0, 65535);
  for (unsigned b : {1u, 2u, 4u, 8u, 16u}) {
    sc.block = b;
    sc.rays = perspective({80, 70, -50}, {18, 14, 11}, {0, 0, 1}, 30, 40, 40);
    expect_exact(sc, "undivided_B" + std::to_string(b));
  }
}

TEST_F(Ess, HardCaseCoordinatesNear4096) {
  Scene sc;
  sc.volume = synth(SynthShape::Blobs, {4096, 8, 8}, VoxelType::UInt8, 0.05, 3);
  sc.tf = TransferFunction::ramp(100, 255);
  sc.settings = settings(64, 8, 2.0, false);
  // Rays along the 4096-voxel axis from both ends, and slightly oblique.
  sc.rays = make_view_rays(axis_view("+x", sc.volume.info.extent(), 8, 8), {1, 1, 1}, 8, 8);
  sc.settings = settings(8, 8, 2.0, false);
  expect_exact(sc, "along_x_4096");
  sc.rays = make_view_rays(axis_view("-x", sc.volume.info.extent(), 8, 8), {1, 1, 1}, 8, 8);
  expect_exact(sc, "against_x_4096");
  sc.settings = settings(64, 8, 1.0, false);
  sc.rays = perspective({4200, 4, 6}, {0, 4, 4}, {0, 0, 1}, 0.3, 64, 8);
  expect_exact(sc, "oblique_4096");
  // B = 1: a block is a voxel, so the positions' rounding near 4096 is 4x larger in blocks than
  // at B = 4 (skipMargin: 2^-5 blocks).
  sc.block = 1;
  expect_exact(sc, "oblique_4096_B1");
  sc.settings = settings(8, 8, 2.0, false);
  sc.rays = make_view_rays(axis_view("-x", sc.volume.info.extent(), 8, 8), {1, 1, 1}, 8, 8);
  expect_exact(sc, "against_x_4096_B1");
}

TEST_F(Ess, HardCaseAllEmptyAndAllOccupied) {
  Scene sc;
  sc.volume = synth(SynthShape::Noise, {40, 40, 40}, VoxelType::UInt8);
  sc.settings = settings(32, 32, 1.0, false);
  sc.rays = perspective({-30, -20, -40}, {20, 20, 20}, {0, 0, 1}, 40, 32, 32);
  TransferFunction transparent;
  transparent.points = {{0, {1, 1, 1, 0}}};
  sc.tf = transparent;  // all empty: distance 255 everywhere, every sample skipped
  expect_exact(sc, "all_empty");
  TransferFunction opaque;
  opaque.points = {{0, {0.5, 0.5, 0.5, 0.02}}};
  sc.tf = opaque;  // all occupied: nothing can be skipped
  expect_exact(sc, "all_occupied");
}

// Octant maps are built per view (only the octants its rays take): one renderer, views from all
// 8 octants in turn under one table, then under a denser one, each bit-identical to --ess none.
// A view whose octant was not built, or not rebuilt after the table changed, would read a plane
// holding nothing defined or the old table's distances, which leap over newly visible samples.
TEST_F(Ess, AnisotropicViewsFromEveryOctantOnOneRendererStayExact) {
  const DenseVolume v = synth(SynthShape::Blobs, {36, 30, 26}, VoxelType::UInt8, 0.05, 17);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping, 1);
  const Vec3 centre{18, 15, 13};
  for (int k = 0; k < 17; ++k) {
    if (k == 0 || k == 8)
      renderer.set_lut(build_lut(TransferFunction::ramp(k == 0 ? 200 : 30, 255), mapping, shader::kLutSize));
    const int o = k % 8;  // the eye in octant o's opposite corner looks into octant o
    const Vec3 eye = centre + Vec3{o & 1 ? 60.0 : -60.0, o & 2 ? 55.0 : -55.0, o & 4 ? 50.0 : -50.0};
    const ViewRays rays = perspective(eye, centre, {0, 0, 1}, 20, 32, 32);
    EXPECT_EQ(view_octants(rays), 1u << o) << o;
    RenderSettings s = settings(32, 32, 1.5, false);
    s.ess = EssMode::None;
    const ImageRGBA none = renderer.render(rays, s);
    s.ess = EssMode::Anisotropic;
    const ImageRGBA aniso = renderer.render(rays, s);
    EXPECT_EQ(std::memcmp(none.pixels.data(), aniso.pixels.data(), none.pixels.size() * sizeof(float)), 0) << "octant " << o;
    EXPECT_GT(max_diff_8bit(none, ImageRGBA(32, 32)), 0) << "the view shows nothing: a weak test";
  }
}

// The octant planes hold column runs along one axis (the view's): views along each axis in turn
// on one renderer, under two tables, each bit-identical to --ess none. Planes left with runs
// along the previous view's axis (read along the new one) skip occupied blocks and fail it.
TEST_F(Ess, AnisotropicColumnRunsFollowTheViewsAxis) {
  const DenseVolume v = synth(SynthShape::Blobs, {36, 30, 26}, VoxelType::UInt8, 0.04, 11);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping, 2);
  const char* axes[] = {"+x", "+z", "-y", "-x", "+y", "-z", "+x"};
  int compared = 0;
  // Renders `rays` without skipping and anisotropic, expects the same bits; whether it shows anything.
  const auto anisotropic_equals_none = [&](const ViewRays& rays, const std::string& label) {
    RenderSettings s = settings(40, 32, 1.5, false);
    s.ess = EssMode::None;
    const ImageRGBA none = renderer.render(rays, s);
    s.ess = EssMode::Anisotropic;
    const ImageRGBA aniso = renderer.render(rays, s);
    EXPECT_EQ(std::memcmp(none.pixels.data(), aniso.pixels.data(), none.pixels.size() * sizeof(float)), 0) << label;
    return max_diff_8bit(none, ImageRGBA(40, 32)) > 0;
  };
  for (const double lo : {120.0, 60.0}) {
    TransferFunction tf;
    tf.points = {{lo, {1, 1, 1, 0}}, {255, {1, 0.5, 0.2, 0.8}}};
    renderer.set_lut(build_lut(tf, mapping, shader::kLutSize));
    for (const char* axis : axes) {
      const ViewRays rays = make_view_rays(axis_view(axis, {36, 30, 26}, 40, 32), {1, 1, 1}, 40, 32);
      compared += anisotropic_equals_none(rays, std::string(axis) + " table from " + std::to_string(lo));
    }
  }
  EXPECT_EQ(compared, 14) << "a view shows nothing: a weak test";
  // Orthographic views tilted off the axis by less than kColumnRunMaxSlope: the rays leave the
  // column sideways, so its one-block width is what keeps these exact.
  const Vec3 tilts[] = {{0.06, -0.04, 1}, {-0.1, 0.02, -1}, {1, 0.11, -0.07}, {0.03, -1, 0.09}};
  for (const Vec3& t : tilts) {
    Camera camera;
    camera.at = {18, 15, 13};
    camera.eye = camera.at - t * 60.0;
    camera.up = std::abs(t.y) > 0.5 ? Vec3{0, 0, 1} : Vec3{0, -1, 0};
    camera.ortho = true;
    camera.ortho_height = 40;
    const ViewRays rays = make_view_rays(camera, {1, 1, 1}, 40, 32);
    ASSERT_TRUE(column_runs_pay(rays, column_axis(rays)));
    const std::string tilt = "tilt " + std::to_string(t.x) + "," + std::to_string(t.y) + "," + std::to_string(t.z);
    EXPECT_TRUE(anisotropic_equals_none(rays, tilt)) << tilt << " shows nothing";
  }
}

TEST_F(Ess, AllEmptyTakesNoSamplesAndAllOccupiedSkipsNothing) {
  const DenseVolume v = synth(SynthShape::Noise, {40, 40, 40}, VoxelType::UInt8);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v, mapping, 4);
  TransferFunction tf;
  tf.points = {{0, {1, 1, 1, 0}}};
  renderer.set_lut(build_lut(tf, mapping, shader::kLutSize));
  const auto distance = renderer.maps().read_distance();
  EXPECT_TRUE(std::all_of(distance.begin(), distance.end(), [](uint8_t d) { return d == 255; }));
  RenderSettings s = settings(32, 32, 1.0, false);
  s.ess = EssMode::Chebyshev;
  const auto rays = perspective({-30, -20, -40}, {20, 20, 20}, {0, 0, 1}, 40, 32, 32);
  EXPECT_EQ(renderer.count(rays, s).volume_samples, 0u);
  tf.points = {{0, {1, 1, 1, 0.01}}};
  renderer.set_lut(build_lut(tf, mapping, shader::kLutSize));
  const auto none_samples = [&] {
    RenderSettings n = s;
    n.ess = EssMode::None;
    return renderer.count(rays, n).volume_samples;
  }();
  EXPECT_EQ(renderer.count(rays, s).volume_samples, none_samples);
}

// The stats variant's subgroup steps (FrameCounters::sample_steps, map_steps): in an orthographic
// view inside the volume's footprint every ray takes the same samples, so without skipping every
// subgroup step has all its lanes (samples = steps x subgroup size); with skipping the lanes per
// step lie between 1 and the subgroup size. Counting one per lane, or none, fails it.
TEST_F(Ess, SubgroupStepsCountTheLanesOfEachStep) {
  gpu::Context& context = shared_context();
  const DenseVolume v = synth(SynthShape::Blobs, {40, 40, 40}, VoxelType::UInt8, 0.05);
  const auto mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  VolumeRenderer renderer(context);
  renderer.upload_volume(v, mapping, 4);
  Camera camera;
  camera.eye = {20, 20, -50};
  camera.at = {20, 20, 20};
  camera.ortho = true;
  camera.ortho_height = 30;  // the 32x32 rays all cross the 40x40 face
  const ViewRays rays = make_view_rays(camera, {1, 1, 1}, 32, 32);
  TransferFunction tf;
  tf.points = {{0, {1, 1, 1, 0.01}}, {255, {1, 1, 1, 0.01}}};
  renderer.set_lut(build_lut(tf, mapping, shader::kLutSize));
  RenderSettings s = settings(32, 32, 1.0, false);
  s.ess = EssMode::None;
  const FrameCounters dense = renderer.count(rays, s);
  ASSERT_GT(dense.volume_samples, 0u);
  EXPECT_EQ(dense.map_steps, 0u);
  if (context.is_cpu_device()) EXPECT_EQ(dense.sample_steps * context.subgroup_size(), dense.volume_samples);
  tf.points = {{0, {1, 1, 1, 0}}, {150, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5}}};
  renderer.set_lut(build_lut(tf, mapping, shader::kLutSize));
  s.ess = EssMode::Chebyshev;
  const FrameCounters sparse = renderer.count(rays, s);
  ASSERT_GT(sparse.volume_samples, 0u);
  ASSERT_GT(sparse.map_samples, 0u);
  EXPECT_LT(sparse.volume_samples, dense.volume_samples);
  for (const auto [lanes, steps] : {std::pair{sparse.volume_samples, sparse.sample_steps},
                                    std::pair{sparse.map_samples, sparse.map_steps}}) {
    EXPECT_LE(steps, lanes);
    EXPECT_LE(lanes, steps * context.subgroup_size());
  }
}

// Effects change only samples whose value is visible, so every effect keeps skipping exact:
// none, block and Chebyshev agree bit for bit, and the none image matches the oracle.
TEST_F(Ess, BitIdenticalWithEveryEffect) {
  std::mt19937_64 rng(606);
  auto uniform = [&](double a, double b) { return a + (b - a) * (double(rng() >> 11) * 0x1.0p-53); };
  const VoxelType types[] = {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Float32, VoxelType::Int16};
  for (int trial = 0; trial < 6; ++trial) {
    Scene sc;
    const Dims dims{uint32_t(uniform(24, 60)), uint32_t(uniform(24, 60)), uint32_t(uniform(24, 60))};
    sc.volume = synth(trial % 2 ? SynthShape::Blobs : SynthShape::Shells, dims, types[trial % 4], 0.1, 300 + trial);
    const auto [lo, hi] = value_range(sc.volume);
    sc.tf = colourful(lo, hi);
    sc.block = trial % 3 == 2 ? 1 : trial % 2 ? 8 : 4;
    sc.settings = settings(44, 40, uniform(0.6, 2.0), trial % 2 == 1);
    Effects& e = sc.settings.effects;
    e.shading = trial != 1;
    e.gradient_opacity = trial % 3 != 0;
    e.gradient_points = {{0.0, 0.1}, {(hi - lo) * 0.05, 1.0}};
    e.jitter = trial >= 2;
    e.jitter_seed = uint32_t(trial);
    if (trial % 2 == 0) {  // a 2D transfer function, gated by the 1D table (sc.tf)
      e.transfer_2d = true;
      e.transfer_2d_rows = {colourful(lo, hi), TransferFunction::ramp(lo + 0.3 * (hi - lo), hi)};
      e.transfer_2d_gradients = {0.0, (hi - lo) * 0.03};
    }
    const Vec3 extent = sc.volume.info.extent(), centre = extent * 0.5;
    const Vec3 dir = normalize(Vec3{uniform(-1, 1), uniform(-1, 1), uniform(-1, 1)});
    sc.rays = perspective(centre + dir * (2.0 * length(extent)), centre, {0, 0, 1}, 40, 44, 40);
    expect_exact(sc, "effects_" + std::to_string(trial));
  }
}

TEST_F(Ess, CellSkippingStepsOverTransparentCellsOfOccupiedBlocks) {
  // Shells: occupied blocks hold many transparent cells around the thin visible layer.
  Scene sc;
  sc.volume = synth(SynthShape::Shells, {48, 40, 36}, VoxelType::UInt8, 0.1, 77);
  const auto [lo, hi] = value_range(sc.volume);
  sc.tf = TransferFunction::ramp(lo + 0.7 * (hi - lo), hi);
  sc.settings = settings(48, 48, 2.0, false);
  const Vec3 extent = sc.volume.info.extent(), centre = extent * 0.5;
  sc.rays = perspective(centre + Vec3{0.4, -0.7, 0.6} * (2.0 * length(extent)), centre, {0, 0, 1}, 40, 48, 48);
  expect_exact(sc, "cells_shells");
  const auto mapping = make_value_mapping(sc.volume.info.type, lo, hi, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(sc.volume, mapping, 4);
  EXPECT_FALSE(renderer.cells().available()) << "no copy of the voxels unless allowed";
  renderer.set_options({.cell_skipping = true});
  renderer.upload_volume(sc.volume, mapping, 4);
  renderer.set_lut(build_lut(sc.tf, mapping, shader::kLutSize));
  ASSERT_TRUE(renderer.cells().available());
  RenderSettings s = sc.settings;
  s.ess = EssMode::Chebyshev;
  const FrameCounters plain = renderer.count(sc.rays, s);
  s.cells = CellSkipping::On;
  const FrameCounters cells = renderer.count(sc.rays, s);
  EXPECT_LT(double(cells.volume_samples), 0.8 * double(plain.volume_samples));
  EXPECT_GT(cells.skipped_samples, plain.skipped_samples);
  EXPECT_GT(renderer.cells().last_build().cells_ms, 0.0);
  // Auto takes it where at most 3/4 of the cells of the masked blocks are visible: here, but
  // not for a table that makes (nearly) every cell visible.
  s.cells = CellSkipping::Auto;
  EXPECT_EQ(renderer.count(sc.rays, s).volume_samples, cells.volume_samples);
  EXPECT_TRUE(renderer.last_variant().cells);
  EXPECT_LE(renderer.cells().visible_fraction(), 0.75);
  renderer.set_lut(build_lut(TransferFunction::ramp(lo - 1.0, hi), mapping, shader::kLutSize));
  s.cells = CellSkipping::Off;
  const FrameCounters opaque = renderer.count(sc.rays, s);
  s.cells = CellSkipping::Auto;
  EXPECT_EQ(renderer.count(sc.rays, s).volume_samples, opaque.volume_samples);
  EXPECT_FALSE(renderer.last_variant().cells);
  EXPECT_GT(renderer.cells().visible_fraction(), 0.75);
  // Other block sizes and float volumes have none, also right after a volume that had one (its
  // map must not survive), and the setting is then ignored: the same image as without it.
  renderer.set_lut(build_lut(sc.tf, mapping, shader::kLutSize));
  renderer.upload_volume(sc.volume, mapping, 8);
  EXPECT_FALSE(renderer.cells().available());
  s.cells = CellSkipping::Off;
  const ImageRGBA b8 = renderer.render(sc.rays, s);
  s.cells = CellSkipping::On;
  const ImageRGBA b8_cells = renderer.render(sc.rays, s);
  EXPECT_FALSE(renderer.last_variant().cells);
  EXPECT_EQ(std::memcmp(b8.pixels.data(), b8_cells.pixels.data(), b8.pixels.size() * sizeof(float)), 0);
  DenseVolume f = synth(SynthShape::Shells, {20, 20, 20}, VoxelType::Float32, 0.1, 5);
  const auto [flo, fhi] = value_range(f);
  renderer.upload_volume(f, make_value_mapping(VoxelType::Float32, flo, fhi, shader::kLutSize), 4);
  EXPECT_FALSE(renderer.cells().available());
  // A volume uploaded without a new table starts from the current one (sc.tf, set before the
  // B = 8 upload): its cell map is built for that table, not for an older one.
  renderer.upload_volume(sc.volume, mapping, 4);
  s.cells = CellSkipping::Auto;
  EXPECT_EQ(renderer.count(sc.rays, s).volume_samples, cells.volume_samples);
  EXPECT_TRUE(renderer.last_variant().cells);
}

// The octants a view's rays may take (the shader's rule: the direction's signs): one for an
// oblique orthographic view, both signs along an axis the view is parallel to or straddles.
// The column runs are read where every ray's lateral slope about the axis is at most 1/8.
TEST(ViewOctants, ColumnRunsPayNearTheAxisOnly) {
  ViewRays ortho;
  ortho.ortho = true;
  ortho.forward = {0, 0, -2};
  EXPECT_EQ(column_axis(ortho), 2);
  EXPECT_TRUE(column_runs_pay(ortho, 2));
  EXPECT_FALSE(column_runs_pay(ortho, 0));  // along x the rays do not move at all
  ortho.forward = {0.2, 0.1, 1.0};          // slope 0.2
  EXPECT_FALSE(column_runs_pay(ortho, 2));
  ortho.forward = {0.1, -0.05, -1.0};
  EXPECT_TRUE(column_runs_pay(ortho, 2));
  EXPECT_EQ(column_axis(ortho), 2);
  ViewRays persp;  // a 30-degree cone about +y: edge rays' slope ~0.27 x sqrt(2)
  persp.forward = {0, 1, 0};
  persp.right = {0.268, 0, 0};
  persp.up = {0, 0, 0.268};
  EXPECT_EQ(column_axis(persp), 1);
  EXPECT_FALSE(column_runs_pay(persp, 1));
  persp.right = {0.05, 0, 0};  // a narrow telephoto view
  persp.up = {0, 0, 0.05};
  EXPECT_TRUE(column_runs_pay(persp, 1));
}

TEST(ViewOctants, CoverEveryRayDirectionsSigns) {
  ViewRays ortho;
  ortho.ortho = true;
  ortho.forward = {0.3, -0.2, 1.0};
  ortho.right = {1, 0, 0};
  ortho.up = {0, 1, 0};
  EXPECT_EQ(view_octants(ortho), 1u << 2);  // y negative
  ortho.forward = {0.0, -0.0, 1.0};  // along z: the shader's +-0 components are not < 0
  EXPECT_EQ(view_octants(ortho), 0x01u);
  ortho.forward = {1e-40, -1e-40, -1.0};
  EXPECT_EQ(view_octants(ortho), 0xF0u);
  ViewRays persp;
  persp.forward = {-0.45, -0.35, -1.0};  // sparsecast's default view: a narrow cone in one octant
  persp.right = {0.13, 0, -0.06};
  persp.up = {0, 0.14, -0.05};
  EXPECT_EQ(view_octants(persp), 1u << 7);
  persp.right = {0.6, 0, 0};  // a wide view straddling x = 0
  EXPECT_EQ(view_octants(persp), (1u << 7) | (1u << 6));
  // Every direction the shader forms lies in the mask: sampled over the image.
  std::mt19937 rng(5);
  for (int trial = 0; trial < 200; ++trial) {
    std::uniform_real_distribution<double> u(-1, 1);
    ViewRays r;
    r.forward = {u(rng), u(rng), u(rng)};
    r.right = Vec3{u(rng), u(rng), u(rng)} * 0.5;
    r.up = Vec3{u(rng), u(rng), u(rng)} * 0.5;
    const uint8_t mask = view_octants(r);
    for (int k = 0; k < 50; ++k) {
      const float a = float(u(rng)), b = float(u(rng));
      const float d[3] = {float(r.forward.x) + a * float(r.right.x) + b * float(r.up.x),
                          float(r.forward.y) + a * float(r.right.y) + b * float(r.up.y),
                          float(r.forward.z) + a * float(r.right.z) + b * float(r.up.z)};
      const unsigned o = (d[0] < 0 ? 1u : 0u) | (d[1] < 0 ? 2u : 0u) | (d[2] < 0 ? 4u : 0u);
      ASSERT_TRUE(mask >> o & 1u) << trial;
    }
  }
}
