// Clipping (issue 28 item 6; core/clip.hpp, shaders/raycast_clip.glsl): a clip box and clip
// planes match the CPU oracle in every blend mode; every skipping mode (block, Chebyshev,
// anisotropic, with and without cell skipping) draws the bits of --ess none under a clip; and
// a clipped image equals the unclipped one bit for bit at every pixel whose ray the clip does
// not cut, differing where it cuts (the samples stay on the unclipped ray's grid); several channels
// are clipped as one. Streamed
// from a brick file: test_sparse.cpp, Sparse.AClippedBrickFileDrawsTheDenseVolumesBits.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "core/clip.hpp"
#include "core/synth.hpp"
#include "util/error.hpp"
#include "gpu_test_support.hpp"
#include "reference/reference_raycaster.hpp"
#include "render/volume_renderer.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class ClipTest : public GpuTest {};

constexpr BlendMode kModes[] = {BlendMode::Composite, BlendMode::Mip, BlendMode::Average, BlendMode::Additive};

bool same_pixel(const ImageRGBA& a, const ImageRGBA& b, unsigned x, unsigned y) {
  return std::memcmp(a.at(x, y), b.at(x, y), 4 * sizeof(float)) == 0;
}

struct Scene {
  DenseVolume volume;
  ValueMapping mapping;
  std::vector<float> lut;
};

Scene make(SynthShape shape, const Dims& dims, VoxelType type, Vec3 spacing) {
  Scene s;
  s.volume = synth(shape, dims, type, 0.1);
  s.volume.info.spacing = spacing;
  const auto [lo, hi] = value_range(s.volume);
  s.mapping = make_value_mapping(type, lo, hi, shader::kLutSize);
  s.lut = build_lut(colourful(lo, hi), s.mapping, shader::kLutSize);
  return s;
}

// A box and two oblique planes in world units, off the sample grids of the views below (a face
// through a sample may keep it on the device and drop it in the oracle: 0.62 of 36 voxels put
// the default view's sample 31 of 51 on the face).
Clip box_clip(Vec3 extent) {
  Clip c;
  c.box = ClipBox{{{0.1337 * extent.x, 0.7123 * extent.x}, {0.2113 * extent.y, 0.9311 * extent.y}, {-5.0, 0.6237 * extent.z}}};
  return c;
}
Clip plane_clip(Vec3 extent) {
  Clip c;
  c.planes = {{extent * 0.47, {1.0, 0.4, -0.3}}, {extent * 0.3, {-0.2, 1.0, 0.7}}};
  return c;
}

// Whether the ray of pixel (px, py) is cut by the clip: its clipped sample range differs from
// the whole segment's, by core/clip.hpp in double precision (as the oracle computes it).
bool cut(const ViewRays& rays, const RenderSettings& s, const TexelClip& clip, Vec3 dims, unsigned px, unsigned py) {
  const double nx = 2.0 * (px + 0.5) / s.width - 1.0, ny = 1.0 - 2.0 * (py + 0.5) / s.height;
  Vec3 o = rays.eye, d = rays.forward + nx * rays.right + ny * rays.up;
  if (rays.ortho) o = rays.eye + nx * rays.right + ny * rays.up, d = rays.forward;
  d = normalize(d);
  double s0 = 0, s1 = 3e38;
  for (int j = 0; j < 3; ++j) {
    if (std::fabs(d[j]) < 1e-20) {
      if (o[j] < 0 || o[j] > dims[j]) return false;  // misses the volume: nothing to cut
      continue;
    }
    const double a = -o[j] / d[j], b = (dims[j] - o[j]) / d[j];
    s0 = std::max(s0, std::min(a, b)), s1 = std::min(s1, std::max(a, b));
  }
  if (!(s1 > s0)) return false;
  double c0 = 0, c1 = 0;
  if (!clip_interval(clip, o, d, c0, c1)) return true;
  // A margin of 1e-3 texels either side: rays whose clip faces come that close to the volume's
  // are left out of both the "cut" and the "not cut" sets.
  if (c0 <= s0 - 1e-3 && c1 >= s1 + 1e-3) return false;
  return true;
}

}  // namespace

TEST_F(ClipTest, ABoxAndPlanesMatchTheOracleInEveryMode) {
  const Scene cases[] = {make(SynthShape::Shells, {48, 40, 36}, VoxelType::UInt8, {1, 1, 1}),
                         make(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt16, {0.8, 1.3, 1.1})};
  for (const Scene& v : cases) {
    VolumeRenderer renderer(shared_context());
    renderer.upload_volume(v.volume, v.mapping);
    renderer.set_lut(v.lut);
    const Vec3 extent = v.volume.info.extent();
    const ViewRays views[] = {make_view_rays(default_view(extent), v.volume.info.spacing, 56, 48),
                              make_view_rays(axis_view("+z", extent, 56, 48), v.volume.info.spacing, 56, 48)};
    for (const ViewRays& rays : views)
      for (const Clip& clip : {box_clip(extent), plane_clip(extent)})
        for (const BlendMode mode : kModes) {
          RenderSettings s = settings(56, 48);
          s.blend = mode;
          s.clip = clip;
          const ImageRGBA gpu = renderer.render(rays, s);
          const ImageRGBA cpu = reference_render(v.volume, v.lut, v.mapping, rays, s).image;
          const int d = max_diff_8bit(gpu, cpu);
          EXPECT_LE(d, 1) << blend_mode_name(mode) << (clip.box ? " box" : " planes") << " "
                          << voxel_type_name(v.volume.info.type);
          // The clip took effect.
          RenderSettings whole = s;
          whole.clip = {};
          EXPECT_GT(max_diff_8bit(gpu, renderer.render(rays, whole)), 10) << blend_mode_name(mode);
        }
    // Jittered starts move the clipped samples as they move the unclipped ones (jitterSegment
    // after clipSegment; a jittered ray takes one sample fewer at its far end).
    RenderSettings s = settings(56, 48);
    s.clip = box_clip(extent);
    s.clip.planes = plane_clip(extent).planes;
    s.effects.jitter = true;
    s.effects.jitter_seed = 11;
    const ImageRGBA gpu = renderer.render(views[0], s);
    EXPECT_LE(max_diff_8bit(gpu, reference_render(v.volume, v.lut, v.mapping, views[0], s).image), 1) << "jitter";
  }
}

TEST_F(ClipTest, SkippingNeverChangesABitUnderAClip) {
  const Scene v = make(SynthShape::Shells, {60, 50, 44}, VoxelType::UInt8, {1, 1, 1});
  VolumeRenderer renderer(shared_context());
  renderer.set_options({.cell_skipping = true});
  renderer.upload_volume(v.volume, v.mapping, 4);
  renderer.set_lut(v.lut);
  const Vec3 extent = v.volume.info.extent();
  const auto views = skipping_views(v.volume.info, 64, 56);
  Clip both = box_clip(extent);
  both.planes = plane_clip(extent).planes;
  for (const ViewRays& rays : views)
    for (const Clip& clip : {box_clip(extent), plane_clip(extent), both})
      for (const BlendMode mode : kModes)
        for (const bool ert : {true, false}) {
          RenderSettings s = settings(64, 56);
          s.blend = mode;
          s.early_ray_termination = ert;
          s.clip = clip;
          s.ess = EssMode::None;
          const ImageRGBA none = renderer.render(rays, s);
          const uint64_t all = renderer.count(rays, s).volume_samples;
          for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic})
            for (const CellSkipping cells : {CellSkipping::Off, CellSkipping::On}) {
              s.ess = ess;
              s.cells = cells;
              const ImageRGBA skipped = renderer.render(rays, s);
              EXPECT_EQ(none.pixels, skipped.pixels)
                  << blend_mode_name(mode) << " with " << ess_mode_name(ess) << (cells == CellSkipping::On ? " + cells" : "")
                  << " under a clip changed the image (max 8-bit difference " << max_diff_8bit(none, skipped) << ")";
              EXPECT_LT(renderer.count(rays, s).volume_samples, all) << "skipping took every sample";
            }
        }
}

TEST_F(ClipTest, AClippedImageEqualsTheWholeOneWhereNoRayIsCut) {
  const Scene v = make(SynthShape::Blobs, {52, 44, 40}, VoxelType::UInt8, {1.2, 1, 0.9});
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(v.volume, v.mapping, 4);
  renderer.set_lut(v.lut);
  const Vec3 extent = v.volume.info.extent();
  const Vec3 dims{52, 44, 40};
  // A box that holds the volume draws its bits; so do planes whose kept side holds it.
  Clip around;
  around.box = ClipBox{{{-1.0, extent.x + 2}, {-0.5, extent.y + 0.5}, {-3.0, extent.z + 1}}};
  around.planes = {{{-1, 0, 0}, {1, 0, 0}}, {{0, 0, extent.z + 1}, {0, 0.1, -1}}};
  const ViewRays views[] = {make_view_rays(default_view(extent), v.volume.info.spacing, 64, 56),
                            make_view_rays(axis_view("-x", extent, 64, 56), v.volume.info.spacing, 64, 56)};
  for (const ViewRays& rays : views)
    for (const BlendMode mode : kModes) {
      RenderSettings s = settings(64, 56);
      s.blend = mode;
      s.ess = EssMode::Chebyshev;
      const ImageRGBA whole = renderer.render(rays, s);
      s.clip = around;
      EXPECT_EQ(renderer.render(rays, s).pixels, whole.pixels) << blend_mode_name(mode) << ": a clip that cuts nothing";
      for (const Clip& clip : {box_clip(extent), plane_clip(extent)}) {
        s.clip = clip;
        const ImageRGBA clipped = renderer.render(rays, s);
        const TexelClip t = texel_clip(clip, v.volume.info.spacing);
        size_t uncut = 0, changed = 0, cut_rays = 0;
        for (unsigned y = 0; y < s.height; ++y)
          for (unsigned x = 0; x < s.width; ++x) {
            if (cut(rays, s, t, dims, x, y)) {
              ++cut_rays;
              changed += !same_pixel(clipped, whole, x, y);
            } else {
              ++uncut;
              EXPECT_TRUE(same_pixel(clipped, whole, x, y))
                  << blend_mode_name(mode) << (clip.box ? " box" : " planes") << ": pixel " << x << "," << y
                  << " is not cut but changed";
            }
          }
        EXPECT_GT(uncut, 200u) << "the test's clip cuts nearly every ray";
        EXPECT_GT(changed, cut_rays / 4) << blend_mode_name(mode) << ": the cut rays hardly changed";
      }
    }
}

TEST(Clip, BadClipsAreOneLineErrors) {
  const auto message = [](const Clip& c) {
    try {
      validate(c);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  Clip empty;
  empty.box = ClipBox{{{0, 10}, {5, 5}, {0, 1}}};
  EXPECT_NE(message(empty).find("empty along y"), std::string::npos) << message(empty);
  Clip nan = empty;
  (*nan.box)[1] = {0, std::nan("")};
  EXPECT_NE(message(nan).find("finite"), std::string::npos) << message(nan);
  Clip zero;
  zero.planes = {{{1, 2, 3}, {0, 0, 0}}};
  EXPECT_NE(message(zero).find("normal must not be zero"), std::string::npos) << message(zero);
  Clip seven;
  seven.planes.assign(7, ClipPlane{{0, 0, 0}, {1, 0, 0}});
  EXPECT_NE(message(seven).find("at most 6"), std::string::npos) << message(seven);
  seven.planes.pop_back();
  EXPECT_EQ(message(seven), "");
  for (const Clip& c : {empty, nan, zero}) EXPECT_EQ(message(c).find('\n'), std::string::npos);
}

// The texel-space planes keep the side the world normal points to, with spacing applied.
TEST(Clip, PlanesKeepTheSideTheirNormalPointsTo) {
  Clip c;
  c.planes = {{{10, 0, 0}, {1, 0, 0}}};
  const TexelClip t = texel_clip(c, {2, 1, 1});  // world x = 10 is texel x = 5
  double s0 = 0, s1 = 0;
  ASSERT_TRUE(clip_interval(t, {0, 1, 1}, {1, 0, 0}, s0, s1));
  EXPECT_DOUBLE_EQ(s0, 5.0);
  EXPECT_GT(s1, 1e30);
  ASSERT_TRUE(clip_interval(t, {8, 1, 1}, {-1, 0, 0}, s0, s1));
  EXPECT_DOUBLE_EQ(s0, 0.0);
  EXPECT_DOUBLE_EQ(s1, 3.0);
  EXPECT_FALSE(clip_interval(t, {4, 1, 1}, {0, 1, 0}, s0, s1));  // parallel, on the cut side
  uint64_t first = 0, end = 0;
  clip_sample_range(2.0, 12.0, 11, 5.0, 8.5, first, end);  // samples at s = 2, 3, ..., 12
  EXPECT_EQ(first, 3u);
  EXPECT_EQ(end, 7u);  // s = 5, 6, 7, 8
  clip_sample_range(2.0, 12.0, 11, -1.0, 1e30, first, end);
  EXPECT_EQ(first, 0u);
  EXPECT_EQ(end, 11u);
}

// Several channels (shaders/raycast_channels.glsl) are clipped as one: the clip restricts the
// ray before the channels' loop, so the oracle's channel mixing matches and skipping stays exact.
TEST_F(ClipTest, SeveralChannelsAreClippedAsOne) {
  const Dims dims{52, 44, 40};
  const std::vector<DenseVolume> volumes = {synth(SynthShape::Shells, dims, VoxelType::UInt8, 0.1),
                                            synth(SynthShape::Blobs, dims, VoxelType::UInt8, 0.1)};
  const std::vector<const DenseVolume*> channels = {&volumes[0], &volumes[1]};
  const ValueMapping mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
  std::vector<float> luts;
  const std::array<double, 3> colours[] = {{1, 0, 0}, {0, 1, 0}};
  for (const auto& c : colours) {
    const auto lut = build_lut(TransferFunction::window(c, 120, 255, 1.0), mapping, shader::kLutSize);
    luts.insert(luts.end(), lut.begin(), lut.end());
  }
  VolumeRenderer renderer(shared_context());
  renderer.upload_channels(channels, mapping, 4);
  renderer.set_lut(luts);
  const Vec3 extent = volumes[0].info.extent();
  const ViewRays rays = make_view_rays(default_view(extent), volumes[0].info.spacing, 56, 48);
  Clip clip = box_clip(extent);
  clip.planes = plane_clip(extent).planes;
  for (const BlendMode mode : kModes) {
    RenderSettings s = settings(56, 48);
    s.blend = mode;
    s.clip = clip;
    s.ess = EssMode::None;
    const ImageRGBA none = renderer.render(rays, s);
    EXPECT_LE(max_diff_8bit(none, reference_render_channels(channels, luts, mapping, rays, s).image), 1)
        << blend_mode_name(mode);
    RenderSettings whole = s;
    whole.clip = {};
    EXPECT_GT(max_diff_8bit(none, renderer.render(rays, whole)), 10) << blend_mode_name(mode) << ": the clip cut nothing";
    for (const EssMode ess : {EssMode::Block, EssMode::Chebyshev, EssMode::Anisotropic}) {
      s.ess = ess;
      EXPECT_EQ(none.pixels, renderer.render(rays, s).pixels) << blend_mode_name(mode) << " with " << ess_mode_name(ess);
    }
  }
}
