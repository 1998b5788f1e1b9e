// The push-constant struct is declared once in shaders/shared_types.h and compiled by both the
// C++ compiler and glslang. This test reads the member offsets that glslang assigned back out of
// the embedded SPIR-V and compares them with offsetof on the C++ side.
#include <gtest/gtest.h>

#include <cstddef>
#include <cstring>
#include <map>
#include <span>
#include <string>

#include "raycast_spv.h"
#include "shared_types.h"

namespace {

constexpr uint32_t kOpName = 5;
constexpr uint32_t kOpMemberDecorate = 72;
constexpr uint32_t kDecorationOffset = 35;

// Member offsets of the struct type named `name` in a SPIR-V module.
std::map<uint32_t, uint32_t> member_offsets(std::span<const uint32_t> words, const std::string& name) {
  EXPECT_EQ(words[0], 0x07230203u) << "not SPIR-V";
  uint32_t struct_id = 0;
  for (size_t i = 5; i < words.size();) {
    const uint32_t count = words[i] >> 16, opcode = words[i] & 0xffff;
    if (count == 0) break;
    if (opcode == kOpName) {
      const char* text = reinterpret_cast<const char*>(&words[i + 2]);
      if (name == std::string(text, strnlen(text, (count - 2) * 4))) struct_id = words[i + 1];
    }
    i += count;
  }
  std::map<uint32_t, uint32_t> offsets;
  for (size_t i = 5; struct_id && i < words.size();) {
    const uint32_t count = words[i] >> 16, opcode = words[i] & 0xffff;
    if (count == 0) break;
    if (opcode == kOpMemberDecorate && words[i + 1] == struct_id && words[i + 3] == kDecorationOffset)
      offsets[words[i + 2]] = words[i + 4];
    i += count;
  }
  return offsets;
}

}  // namespace

TEST(SharedLayout, RayCastParamsOffsetsMatchGlsl) {
  using sparsecast::shader::RayCastParams;
  const auto offsets = member_offsets(std::span<const uint32_t>(raycast_spv, sizeof(raycast_spv) / 4),
                                      "RayCastParams");
  const std::map<uint32_t, uint32_t> expected = {
      {0, offsetof(RayCastParams, eye)},           {1, offsetof(RayCastParams, inv_block_size)},
      {2, offsetof(RayCastParams, forward)},       {3, offsetof(RayCastParams, max_dim)},
      {4, offsetof(RayCastParams, right)},         {5, offsetof(RayCastParams, sampling)},
      {6, offsetof(RayCastParams, up)},            {7, offsetof(RayCastParams, ert_threshold)},
      {8, offsetof(RayCastParams, dims)},          {9, offsetof(RayCastParams, lut_scale)},
      {10, offsetof(RayCastParams, coarse_dims)},  {11, offsetof(RayCastParams, coarse_scale)},
      {12, offsetof(RayCastParams, image_size)},   {13, offsetof(RayCastParams, lut_offset)},
      {14, offsetof(RayCastParams, flags)},        {15, offsetof(RayCastParams, slab_depth)},
      {16, offsetof(RayCastParams, column_axis)},  {17, offsetof(RayCastParams, tile_x)},
      {18, offsetof(RayCastParams, tile_y)}};
  EXPECT_EQ(offsets, expected);
  EXPECT_EQ(sizeof(RayCastParams), offsets.rbegin()->second + 4u);
  EXPECT_LE(sizeof(RayCastParams), 128u) << "push constants beyond the guaranteed 128 bytes";
}

TEST(SharedLayout, EffectParamsOffsetsMatchGlsl) {
  using sparsecast::shader::EffectParams;
  const auto offsets = member_offsets(std::span<const uint32_t>(raycast_spv, sizeof(raycast_spv) / 4), "EffectParams");
  const std::map<uint32_t, uint32_t> expected = {
      {0, offsetof(EffectParams, material)},        {1, offsetof(EffectParams, spacing)},
      {2, offsetof(EffectParams, gradient_map)},    {3, offsetof(EffectParams, counts)},
      {4, offsetof(EffectParams, light_direction)}, {5, offsetof(EffectParams, light_colour)},
      {6, offsetof(EffectParams, gradient_lut)},    {7, offsetof(EffectParams, transfer_2d)},
      {8, offsetof(EffectParams, transfer_2d_gradients)},
      {9, offsetof(EffectParams, clip_box_lo)},     {10, offsetof(EffectParams, clip_box_hi)},
      {11, offsetof(EffectParams, clip_planes)},    {12, offsetof(EffectParams, clip_counts)},
      {13, offsetof(EffectParams, table_prefix)}};
  EXPECT_EQ(offsets, expected);
  EXPECT_EQ(sizeof(EffectParams), offsetof(EffectParams, table_prefix) + 16u);
}

// The ray caster's binding table (RayCastPass::binding_types) is the layout every
// variant's pipeline is made with: each binding the shaders declare must be there with the type
// they declare, in both builds (with and without the effects' code). Bindings the table has and
// a build does not declare (the effects' buffers in the build without them) are allowed.
#include "gpu/spirv_reflect.hpp"
#include "raycast_noeffects_spv.h"
#include "render/volume_renderer.hpp"

TEST(SharedLayout, TheRayCastersBindingTableMatchesTheShadersDeclarations) {
  const auto table = sparsecast::RayCastPass::binding_types();
  const std::span<const uint32_t> builds[] = {std::span<const uint32_t>(raycast_spv, sizeof raycast_spv / 4),
                                              std::span<const uint32_t>(raycast_noeffects_spv, sizeof raycast_noeffects_spv / 4)};
  for (size_t b = 0; b < 2; ++b) {
    const auto declared = sparsecast::gpu::reflect_bindings(builds[b]);
    ASSERT_FALSE(declared.empty());
    for (const auto& [binding, type] : declared) {
      ASSERT_LT(binding, table.size()) << "build " << b << " declares binding " << binding << " beyond the table";
      EXPECT_EQ(table[binding], type) << "build " << b << ", binding " << binding;
    }
    if (b == 0) EXPECT_EQ(declared.size(), table.size()) << "the full build declares every binding of the table";
  }
}
