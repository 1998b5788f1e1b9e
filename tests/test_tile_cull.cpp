// Screen-space tile culling (render/tile_cull.hpp, issue 31 item 3): the ray cast dispatches only
// the 8x8 tiles whose rays may meet the volume's box and clears the others. The tile list never
// leaves out a tile with a ray that hits the box (checked pixel by pixel in double against many
// cameras), and a culled frame has the bits of an unculled one: views where the box covers a
// small part of the image, grazing and orthographic views, every blend mode, with and without
// skipping and jitter, tiles of a large still, and a camera inside the box (nothing culled).
// The list dealt to lavapipe's threads (deal_tiles) holds every tile once and keeps the bits.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <set>

#include "gpu_test_support.hpp"
#include "render/tile_cull.hpp"
#include "render/volume_renderer.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class TileCulling : public GpuTest {};

size_t nonzero_pixels(const ImageRGBA& image) {
  size_t n = 0;
  for (size_t i = 0; i < image.pixels.size(); i += 4)
    n += image.pixels[i] != 0 || image.pixels[i + 1] != 0 || image.pixels[i + 2] != 0 || image.pixels[i + 3] != 0;
  return n;
}

// Whether the ray of pixel (px, py) meets the box [0, dims] (s >= 0, far > near), in double
// from the float parameters the shader reads (generateRay and intersectVolume without rounding).
bool exact_hit(const shader::RayCastParams& p, unsigned px, unsigned py) {
  const double x = 2.0 * (px + 0.5) / p.image_size.x - 1.0, y = 1.0 - 2.0 * (py + 0.5) / p.image_size.y;
  const double e[3] = {p.eye.x, p.eye.y, p.eye.z}, f[3] = {p.forward.x, p.forward.y, p.forward.z};
  const double r[3] = {p.right.x, p.right.y, p.right.z}, u[3] = {p.up.x, p.up.y, p.up.z};
  const double d[3] = {p.dims.x, p.dims.y, p.dims.z};
  const bool ortho = (p.flags & shader::kFlagOrthographic) != 0;
  double near = 0, far = 1e300;
  for (int j = 0; j < 3; ++j) {
    const double o = ortho ? e[j] + x * r[j] + y * u[j] : e[j];
    const double dir = ortho ? f[j] : f[j] + x * r[j] + y * u[j];
    if (dir == 0) {
      if (o < 0 || o > d[j]) return false;
      continue;
    }
    const double s0 = -o / dir, s1 = (d[j] - o) / dir;
    near = std::max(near, std::min(s0, s1)), far = std::min(far, std::max(s0, s1));
  }
  return far > near;
}

ViewRays orthographic(Vec3 eye, Vec3 at, Vec3 up, double height, unsigned w, unsigned h) {
  Camera c;
  c.eye = eye, c.at = at, c.up = up, c.ortho = true, c.ortho_height = height;
  return make_view_rays(c, {1, 1, 1}, w, h);
}

DenseVolume opaque_volume(Dims dims) {
  DenseVolume v;
  v.info.dims = dims;
  v.info.type = VoxelType::UInt8;
  v.data.assign(v.info.voxel_count(), 200);
  v.data[0] = 0;  // the value range 0..200
  return v;
}

}  // namespace

// Every pixel whose exact ray meets the box lies in a listed tile, over random cameras (near and
// far, perspective and orthographic, odd image sizes, tiles of a larger image), and culling does
// leave tiles out (most of them where the box is far).
TEST(TileCull, ListsEveryTileWithARayThatHitsTheBox) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), pos(0.0, 1.0);
  const Dims dims_cases[] = {{40, 30, 20}, {732, 259, 19}, {7, 300, 5}};
  const unsigned sizes[][2] = {{37, 29}, {64, 64}, {200, 120}, {96, 160}};
  int culled_cases = 0, far_cases = 0, far_culled_well = 0, cases = 0;
  for (int c = 0; c < 600; ++c) {
    const Dims dims = dims_cases[c % 3];
    const Vec3 extent{double(dims[0]), double(dims[1]), double(dims[2])}, centre = extent * 0.5;
    const double size = length(extent);
    const double distance = size * std::pow(10.0, -0.7 + 2.0 * pos(rng));  // 0.2 .. 20 diagonals from the centre
    const Vec3 direction = normalize(Vec3{unit(rng), unit(rng), unit(rng)});
    const Vec3 eye = centre + direction * distance;
    const Vec3 at = centre + Vec3{unit(rng), unit(rng), unit(rng)} * (0.3 * size);
    const Vec3 up = normalize(Vec3{unit(rng), unit(rng), unit(rng)});
    if (std::abs(dot(up, normalize(at - eye))) > 0.95) continue;
    const unsigned w = sizes[c % 4][0], h = sizes[c % 4][1];
    const bool ortho = c % 5 == 0;
    const double fov = 5.0 + 100.0 * pos(rng);
    const ViewRays rays = ortho ? orthographic(eye, at, up, size * (0.2 + 2.0 * pos(rng)), w, h)
                                : perspective(eye, at, up, fov, w, h);
    RenderSettings s = settings(w, h);
    VolumeInfo info;
    info.dims = dims;
    const ValueMapping mapping = make_value_mapping(VoxelType::UInt8, 0, 255, shader::kLutSize);
    shader::RayCastParams p = make_raycast_params(info, rays, mapping, s, 1);
    // Every other case a tile of the image (origin on the 8x8 grid, to the image's edge).
    unsigned region_w = w, region_h = h;
    if (c % 2) {
      p.tile_x = 8 * (c % 3), p.tile_y = 8 * (c % 2);
      region_w = w - p.tile_x, region_h = h - p.tile_y;
    }
    const TileCull cull = cull_tiles(p, region_w, region_h);
    ++cases;
    ASSERT_EQ(cull.tiles_x, (region_w + 7) / 8);
    ASSERT_EQ(cull.tiles_y, (region_h + 7) / 8);
    const std::set<uint32_t> listed(cull.tiles.begin(), cull.tiles.end());
    ASSERT_EQ(listed.size(), cull.tiles.size()) << "a tile listed twice";
    for (const uint32_t t : cull.tiles) ASSERT_TRUE((t & 0xffff) < cull.tiles_x && (t >> 16) < cull.tiles_y);
    const bool far = !ortho && distance > 5 * size && fov > 40;  // the box within ~13 degrees of a 40+ degree view
    far_cases += far;
    if (cull.all) continue;
    ++culled_cases;
    far_culled_well += far && 4 * cull.tiles.size() < size_t(cull.tiles_x) * cull.tiles_y;
    for (unsigned py = 0; py < region_h; ++py)
      for (unsigned px = 0; px < region_w; ++px)
        if (exact_hit(p, p.tile_x + px, p.tile_y + py)) {
          ASSERT_TRUE(listed.count((px / 8) | (py / 8) << 16))
              << "case " << c << ": pixel (" << p.tile_x + px << ", " << p.tile_y + py << ") hits the box, its tile is not listed";
        }
  }
  std::printf("[ culling ] %d of %d cameras culled tiles; %d of %d far ones left out over 3/4 of the tiles\n", culled_cases,
              cases, far_culled_well, far_cases);
  EXPECT_GT(culled_cases, cases / 3);
  EXPECT_GT(far_culled_well, far_cases * 3 / 4);
}

// A culled frame has the bits of an unculled one. The opaque volume makes every ray that takes a
// sample non-zero, so a tile wrongly left out shows; the blobs give real pictures in every mode.
TEST_F(TileCulling, CulledFramesHaveTheBitsOfUnculledOnes) {
  struct Case {
    DenseVolume volume;
    TransferFunction tf;
  };
  Case cases[] = {{opaque_volume({40, 30, 20}), TransferFunction::ramp(0, 255)},
                  {synth(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt16, 0.12), {}}};
  {
    const auto [lo, hi] = value_range(cases[1].volume);
    cases[1].tf = colourful(lo, hi);
  }
  const unsigned w = 96, h = 80;
  for (const Case& c : cases) {
    const auto [lo, hi] = value_range(c.volume);
    const ValueMapping mapping = make_value_mapping(c.volume.info.type, lo, hi, shader::kLutSize);
    VolumeRenderer renderer(shared_context());
    renderer.upload_volume(c.volume, mapping, 4);
    renderer.set_lut(build_lut(c.tf, mapping, shader::kLutSize));
    const Vec3 extent = c.volume.info.extent(), centre = extent * 0.5;
    const double size = length(extent);
    struct View {
      const char* name;
      ViewRays rays;
      bool small;  // the box covers a small part of the image: most tiles are left out
    };
    const View views[] = {
        {"far", perspective(centre + Vec3{0.4, -0.5, 0.7} * (12 * size), centre, {0, 0, 1}, 30, w, h), true},
        {"far, off centre", perspective(centre + Vec3{-0.6, 0.3, 0.5} * (8 * size), centre + Vec3{0.7, 0.2, 0} * size,
                                        {0, 1, 0}, 40, w, h), true},
        {"near, grazing", perspective(Vec3{extent.x * 1.3, extent.y * 0.5, extent.z + 0.01}, Vec3{0, extent.y * 0.5, extent.z},
                                      {0, 0, 1}, 50, w, h), false},
        {"orthographic", orthographic(centre + Vec3{0.5, 0.6, -0.6} * (2 * size), centre, {0, 1, 0}, 6 * size, w, h), true},
        {"default", make_view_rays(default_view(extent), c.volume.info.spacing, w, h), false},
    };
    for (const View& v : views)
      for (const BlendMode mode : {BlendMode::Composite, BlendMode::Mip, BlendMode::MinIp, BlendMode::Average,
                                   BlendMode::Additive})
        for (const EssMode ess : {EssMode::None, EssMode::Anisotropic})
          for (const bool jitter : {false, true}) {
            if (jitter && mode != BlendMode::Composite) continue;
            RenderSettings s = settings(w, h);
            s.blend = mode, s.ess = ess, s.effects.jitter = jitter;
            renderer.set_options({.tile_culling = false});
            const ImageRGBA plain = renderer.render(v.rays, s);
            EXPECT_EQ(renderer.last_listed_tiles(), RayCastPass::kAllTiles);
            renderer.set_options({.tile_culling = true});
            const ImageRGBA culled = renderer.render(v.rays, s);
            const uint32_t listed = renderer.last_listed_tiles(), tiles = ((w + 7) / 8) * ((h + 7) / 8);
            const std::string what = std::string(v.name) + ", " + blend_mode_name(mode) + ", " + ess_mode_name(ess) +
                                     (jitter ? ", jitter" : "");
            if (mode == BlendMode::Composite) {
              EXPECT_GT(nonzero_pixels(plain), 0u) << what;
            }
            EXPECT_TRUE(same_bits(plain, culled)) << what << ": culling changed the image (max 8-bit difference "
                                                  << max_diff_8bit(plain, culled) << ")";
            if (v.small) {
              EXPECT_LT(4 * size_t(listed), size_t(tiles)) << what << ": " << listed << " of " << tiles << " tiles";
            }
          }
  }
}

// Tiles of a large still (RayCastPass::render with a tile origin) keep the untiled image's bits
// with culling, and the timed frames (RayCastPass::time) run the culled dispatch.
TEST_F(TileCulling, TilesOfAStillAndTimedFramesCull) {
  const DenseVolume volume = opaque_volume({40, 30, 20});
  const ValueMapping mapping = make_value_mapping(volume.info.type, 0, 200, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(volume, mapping, 4);
  renderer.set_lut(build_lut(TransferFunction::ramp(0, 255), mapping, shader::kLutSize));
  const Vec3 extent = volume.info.extent(), centre = extent * 0.5;
  const unsigned w = 100, h = 84;
  const ViewRays rays = perspective(centre + Vec3{0.4, -0.5, 0.7} * (3 * length(extent)), centre + Vec3{10, 5, 0}, {0, 0, 1},
                                    30, w, h);
  const RenderSettings s = settings(w, h);
  renderer.set_options({.tile_culling = false});
  const ImageRGBA whole = renderer.render(rays, s);
  renderer.set_options({.tile_culling = true});
  ImageRGBA part;
  size_t tiles_culled = 0;
  for (unsigned y = 0; y < h; y += 32)
    for (unsigned x = 0; x < w; x += 48) {
      const unsigned tw = std::min(48u, w - x), th = std::min(32u, h - y);
      renderer.render_tile(rays, s, x, y, tw, th, part);
      tiles_culled += renderer.last_listed_tiles() != RayCastPass::kAllTiles;
      for (unsigned row = 0; row < th; ++row)
        ASSERT_EQ(std::memcmp(&part.pixels[size_t(row) * tw * 4], &whole.pixels[(size_t(y + row) * w + x) * 4],
                              tw * 4 * sizeof(float)), 0)
            << "tile (" << x << ", " << y << ") row " << row;
    }
  EXPECT_GT(tiles_culled, 0u);
  EXPECT_GT(nonzero_pixels(whole), 0u);
  const std::vector<double> ms = renderer.time_frames(rays, s, 2);
  EXPECT_EQ(ms.size(), 2u);
  EXPECT_NE(renderer.last_listed_tiles(), RayCastPass::kAllTiles);
  // The timed frames leave the culled frame in the output: the next render reads it back the same.
  EXPECT_TRUE(same_bits(renderer.render(rays, s), whole));
}

// A camera inside the box: every ray meets it, nothing is culled, and the image is the unculled one.
TEST_F(TileCulling, ACameraInsideTheBoxTracesEveryTile) {
  const DenseVolume volume = opaque_volume({40, 36, 44});  // every ray from inside takes samples
  const ValueMapping mapping = make_value_mapping(volume.info.type, 0, 200, shader::kLutSize);
  VolumeRenderer renderer(shared_context());
  renderer.upload_volume(volume, mapping, 4);
  renderer.set_lut(build_lut(TransferFunction::ramp(0, 255), mapping, shader::kLutSize));
  const unsigned w = 72, h = 64;
  for (const ViewRays& rays : {perspective({20, 18, 22}, {0, 0, 0}, {0, 0, 1}, 60, w, h),
                               perspective({39, 1, 43}, {0, 36, 0}, {0, 0, 1}, 90, w, h)}) {
    RenderSettings s = settings(w, h);
    renderer.set_options({.tile_culling = false});
    const ImageRGBA plain = renderer.render(rays, s);
    renderer.set_options({.tile_culling = true});
    const ImageRGBA culled = renderer.render(rays, s);
    EXPECT_EQ(renderer.last_listed_tiles(), RayCastPass::kAllTiles);
    EXPECT_TRUE(same_bits(plain, culled));
    EXPECT_GT(nonzero_pixels(culled), size_t(w) * h * 9 / 10);
  }
}

// The output image keeps its texels between frames and only tiles that may be non-zero are
// zeroed: a camera that moves the box across the image, and frames of other sizes between, leave
// nothing behind (each frame equals an unculled renderer's).
TEST_F(TileCulling, AMovingCameraLeavesNothingBehind) {
  const DenseVolume volume = opaque_volume({40, 30, 20});
  const ValueMapping mapping = make_value_mapping(volume.info.type, 0, 200, shader::kLutSize);
  const std::vector<float> lut = build_lut(TransferFunction::ramp(0, 255), mapping, shader::kLutSize);
  VolumeRenderer culled(shared_context()), plain(shared_context());
  plain.set_options({.tile_culling = false});
  for (VolumeRenderer* r : {&culled, &plain}) r->upload_volume(volume, mapping, 4), r->set_lut(lut);
  const Vec3 centre = volume.info.extent() * 0.5;
  const double size = length(volume.info.extent());
  const unsigned sizes[][2] = {{96, 80}, {96, 80}, {64, 48}, {96, 80}, {120, 88}, {96, 80}, {96, 80}, {40, 40}, {96, 80}};
  int culled_frames = 0;
  for (int k = 0; k < 9; ++k) {
    const unsigned w = sizes[k][0], h = sizes[k][1];
    const Vec3 eye = centre + Vec3{0.4, -0.5, 0.7} * (4 * size);
    const Vec3 at = centre + Vec3{std::cos(0.9 * k), std::sin(0.9 * k), 0.3 * (k % 3 - 1)} * (0.6 * size);
    const ViewRays rays = perspective(eye, at, {0, 0, 1}, 35, w, h);
    const RenderSettings s = settings(w, h);
    const ImageRGBA a = culled.render(rays, s), b = plain.render(rays, s);
    culled_frames += culled.last_listed_tiles() != RayCastPass::kAllTiles;
    EXPECT_TRUE(same_bits(a, b)) << "frame " << k << " (" << w << "x" << h << "): max 8-bit difference " << max_diff_8bit(a, b);
    EXPECT_GT(nonzero_pixels(b), 0u) << "frame " << k;
  }
  EXPECT_GE(culled_frames, 7);
}

// The list dealt to T threads (deal_tiles): the same tiles, each once; the runs are the rows
// ty mod T = 0, 1, .. T - 1 in that order, each in the list's own order.
TEST(TileCull, DealingGivesEachThreadEveryTthRow) {
  std::vector<uint32_t> list;
  for (uint32_t ty = 0; ty < 11; ++ty)
    for (uint32_t tx = ty % 3; tx < 13 - ty % 2; ++tx) list.push_back(tx | ty << 16);  // rows of unlike lengths
  for (const unsigned threads : {1u, 2u, 3u, 4u, 7u, 16u}) {
    std::vector<uint32_t> dealt = list;
    deal_tiles(dealt, threads);
    ASSERT_EQ(dealt.size(), list.size()) << threads;
    EXPECT_EQ(std::multiset<uint32_t>(dealt.begin(), dealt.end()), std::multiset<uint32_t>(list.begin(), list.end()))
        << threads << " threads";
    if (threads == 1) EXPECT_EQ(dealt, list);
    for (size_t k = 1; k < dealt.size(); ++k) {
      const uint32_t run = (dealt[k] >> 16) % threads, before = (dealt[k - 1] >> 16) % threads;
      EXPECT_LE(before, run) << threads << " threads, place " << k;
      // Within a run, the list's row order (tx | ty << 16 grows along it).
      if (run == before) EXPECT_LT(dealt[k - 1], dealt[k]) << threads << " threads, place " << k;
    }
  }
  const std::vector<uint32_t> every = all_tiles(5, 3);
  ASSERT_EQ(every.size(), 15u);
  EXPECT_EQ(every[7], 2u | 1u << 16);
}

// Dealt to any number of threads, culled or not, a frame has the bits of the undealt grid's.
// The output image keeps its texels between frames, so before each dealt frame the renderer
// draws the other view: a tile the list left out would show that view's pixels.
TEST_F(TileCulling, DealtListsKeepTheBits) {
  const DenseVolume volume = synth(SynthShape::Blobs, {40, 36, 44}, VoxelType::UInt16, 0.12);
  const auto [lo, hi] = value_range(volume);
  const ValueMapping mapping = make_value_mapping(volume.info.type, lo, hi, shader::kLutSize);
  const std::vector<float> lut = build_lut(colourful(lo, hi), mapping, shader::kLutSize);
  VolumeRenderer grid(shared_context()), dealt(shared_context());
  grid.set_options({.tile_culling = false, .dispatch_threads = 1});
  for (VolumeRenderer* r : {&grid, &dealt}) r->upload_volume(volume, mapping, 4), r->set_lut(lut);
  const Vec3 extent = volume.info.extent(), centre = extent * 0.5;
  const unsigned w = 100, h = 84;
  const ViewRays views[] = {perspective(centre + Vec3{0.4, -0.5, 0.7} * (3 * length(extent)), centre, {0, 0, 1}, 30, w, h),
                            make_view_rays(default_view(extent), volume.info.spacing, w, h)};
  for (int v = 0; v < 2; ++v)
    for (const EssMode ess : {EssMode::None, EssMode::Anisotropic}) {
      RenderSettings s = settings(w, h);
      s.ess = ess;
      const ImageRGBA expected = grid.render(views[v], s);
      ASSERT_GT(nonzero_pixels(expected), size_t(w) * h / 20);
      for (const bool culling : {false, true})
        for (const unsigned threads : {2u, 3u, 7u}) {
          dealt.set_options({.tile_culling = culling, .dispatch_threads = threads});
          const ImageRGBA other = dealt.render(views[1 - v], s);
          ASSERT_FALSE(same_bits(other, expected));
          const ImageRGBA image = dealt.render(views[v], s);
          if (!culling) EXPECT_EQ(dealt.last_listed_tiles(), RayCastPass::kAllTiles);
          EXPECT_TRUE(same_bits(expected, image)) << "view " << v << ", " << threads << " threads, culling " << culling
                                                  << ", " << ess_mode_name(ess) << ": max 8-bit difference "
                                                  << max_diff_8bit(expected, image);
        }
    }
}
