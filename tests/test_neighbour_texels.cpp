// Neighbour texels (kSpecNeighbourTexels, issue 31 item 1): the exact filter of a dense
// one-channel volume reads two texels of a copy that holds each texel's x/y neighbours instead of
// eight of the volume. The copy holds the same values converted by the same rule, so every image
// keeps its bits: every voxel type, blend mode, skipping mode and effect, at the volume's edges.
#include <gtest/gtest.h>

#include <cstring>

#include "gpu_test_support.hpp"
#include "render/neighbour_texels.hpp"
#include "render/volume_renderer.hpp"
#include "test_helpers.hpp"

using namespace sparsecast;
using namespace sparsecast::test_support;

namespace {

class NeighbourTexelsTest : public GpuTest {};

// The copy's texel (x, y, z), component c, as the host packs it.
template <typename T>
T component(const std::vector<uint8_t>& packed, const Dims& d, size_t x, size_t y, size_t z, size_t c) {
  T v;
  std::memcpy(&v, packed.data() + (((z * d[1] + y) * d[0] + x) * 4 + c) * sizeof(T), sizeof(T));
  return v;
}

}  // namespace

// Texel (x, y) of slice z holds (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1), the + 1 clamped
// to the last texel; Int16 biased as the volume image is (+32768: the sign bit flipped).
TEST(NeighbourTexelsPacking, HoldsTheClampedNeighboursAsTheVolumeImageStoresThem) {
  for (VoxelType type : {VoxelType::UInt8, VoxelType::Int16}) {
    const DenseVolume v = synth(SynthShape::Noise, {5, 4, 3}, type);
    const Dims& d = v.info.dims;
    std::vector<uint8_t> packed(NeighbourTexels::bytes(v.info));
    pack_neighbour_texels(v.info, v.data.data(), 1, 2, packed.data() + d[0] * d[1] * 4 * voxel_size(type));
    for (size_t z = 1; z < 3; ++z)
      for (size_t y = 0; y < d[1]; ++y)
        for (size_t x = 0; x < d[0]; ++x) {
          const size_t x1 = std::min<size_t>(x + 1, d[0] - 1), y1 = std::min<size_t>(y + 1, d[1] - 1);
          const std::array<std::array<size_t, 2>, 4> at{{{x, y}, {x1, y}, {x, y1}, {x1, y1}}};
          for (size_t c = 0; c < 4; ++c) {
            const double value = v.raw(at[c][0], at[c][1], z);
            if (type == VoxelType::UInt8)
              EXPECT_EQ(component<uint8_t>(packed, d, x, y, z, c), value) << x << " " << y << " " << z << " " << c;
            else
              EXPECT_EQ(int(component<uint16_t>(packed, d, x, y, z, c)) - 32768, value) << x << " " << y << " " << z;
          }
        }
  }
}

// Two renderers of the same volume, one with the copy: the same float image, bit for bit, in
// every blend mode (iso shaded, composite also shaded: the gradient's six samples), with and
// without skipping, from two views; and the variant is taken only with the exact filter.
TEST_F(NeighbourTexelsTest, TheExactFilterKeepsItsBitsInEveryTypeAndMode) {
  const DenseVolume volumes[] = {synth(SynthShape::Blobs, {23, 19, 17}, VoxelType::UInt8, 0.3, 3),
                                 synth(SynthShape::Blobs, {21, 18, 16}, VoxelType::UInt16, 0.3, 4),
                                 synth(SynthShape::Noise, {17, 15, 13}, VoxelType::Int16),
                                 synth(SynthShape::Noise, {16, 17, 15}, VoxelType::Float32)};
  for (const DenseVolume& volume : volumes) {
    const std::string type(voxel_type_name(volume.info.type));
    const auto [lo, hi] = value_range(volume);
    const ValueMapping mapping = make_value_mapping(volume.info.type, lo, hi, shader::kLutSize);
    const std::vector<float> lut = build_lut(colourful(lo, hi), mapping, shader::kLutSize);
    VolumeRenderer eight(shared_context()), two(shared_context());
    two.set_options({.neighbour_texels = true});
    for (VolumeRenderer* r : {&eight, &two}) {
      r->upload_volume(volume, mapping, 2);
      r->set_lut(lut);
    }
    size_t compared = 0;
    for (const ViewRays& rays : skipping_views(volume.info, 40, 36))
      for (BlendMode blend : {BlendMode::Composite, BlendMode::Mip, BlendMode::MinIp, BlendMode::Average,
                              BlendMode::Additive, BlendMode::Iso})
        for (bool shaded : {false, true})
          for (EssMode ess : {EssMode::None, EssMode::Anisotropic}) {
            if (blend == BlendMode::Iso && !shaded) continue;  // iso is drawn shaded
            if (shaded && blend != BlendMode::Iso && blend != BlendMode::Composite) continue;
            RenderSettings s = settings(40, 36, 1.3);
            s.filter = Filter::Exact;
            s.blend = blend;
            s.ess = ess;
            s.effects.shading = shaded;
            s.iso_value = lo + 0.45 * (hi - lo);
            const ImageRGBA a = eight.render(rays, s), b = two.render(rays, s);
            EXPECT_FALSE(eight.last_variant().neighbour_texels);
            EXPECT_TRUE(two.last_variant().neighbour_texels);
            EXPECT_TRUE(same_bits(a, b)) << type << ", " << blend_mode_name(blend) << (shaded ? " shaded" : "") << ", "
                                         << ess_mode_name(ess);
            ++compared;
          }
    EXPECT_EQ(compared, 28u)  // 2 views x (composite 4, MIP/MinIP/average/additive 2 each, iso 2)
        << type;
    // The linear filter reads the volume itself.
    RenderSettings s = settings(40, 36, 1.3);
    s.filter = Filter::Linear;
    two.render(skipping_views(volume.info, 40, 36)[0], s);
    EXPECT_FALSE(two.last_variant().neighbour_texels) << type;
  }
}

// Several channels never take it (their texels are the channels, or stacked along z).
TEST_F(NeighbourTexelsTest, NotForSeveralChannels) {
  const DenseVolume a = synth(SynthShape::Blobs, {16, 16, 12}, VoxelType::UInt8, 0.3, 1);
  const DenseVolume b = synth(SynthShape::Blobs, {16, 16, 12}, VoxelType::UInt8, 0.3, 2);
  const auto [lo, hi] = value_range(a);
  const ValueMapping mapping = make_value_mapping(VoxelType::UInt8, lo, hi, shader::kLutSize);
  std::vector<float> lut = build_lut(colourful(lo, hi), mapping, shader::kLutSize);
  lut.insert(lut.end(), lut.begin(), lut.end());
  VolumeRenderer r(shared_context());
  r.set_options({.neighbour_texels = true});
  const DenseVolume* both[] = {&a, &b};
  r.upload_channels(both, mapping, 2);
  r.set_lut(lut);
  RenderSettings s = settings(16, 16);
  s.filter = Filter::Exact;
  r.render(skipping_views(a.info, 16, 16)[0], s);
  EXPECT_FALSE(r.last_variant().neighbour_texels);
}
