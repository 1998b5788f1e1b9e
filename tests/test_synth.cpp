// The synthetic volumes (issue 31 item 4): the heart's fast rows against the first version's
// per-voxel loop, kept here verbatim as the oracle, and the "synth:" input spec.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <vector>

#include "core/synth.hpp"
#include "util/error.hpp"

using namespace sparsecast;

namespace {

// The first version of SynthShape::Heart (core/synth.cpp before issue 31), voxel by voxel.
void store_v1(VoxelType type, double v, uint8_t* out, size_t index) {
  v = std::clamp(v, 0.0, 1.0);
  switch (type) {
    case VoxelType::UInt8: out[index] = uint8_t(std::lround(v * 255.0)); break;
    case VoxelType::UInt16: {
      const uint16_t q = uint16_t(std::lround(v * 65535.0));
      std::memcpy(out + index * 2, &q, 2);
      break;
    }
    case VoxelType::Int16: {
      const int16_t q = int16_t(std::lround(v * 4000.0 - 1000.0));
      std::memcpy(out + index * 2, &q, 2);
      break;
    }
    case VoxelType::Float32: {
      const float q = float(v);
      std::memcpy(out + index * 4, &q, 4);
      break;
    }
  }
}

std::vector<uint8_t> heart_v1(const SynthOptions& o) {
  constexpr int kChambers = 4;
  constexpr double kCentre[kChambers][3] = {{-0.28, 0.05, -0.2}, {0.3, 0.0, -0.15}, {-0.25, -0.05, 0.5}, {0.28, -0.05, 0.5}};
  constexpr double kRadius[kChambers][3] = {{0.36, 0.42, 0.5}, {0.3, 0.45, 0.46}, {0.29, 0.31, 0.24}, {0.27, 0.31, 0.24}};
  std::vector<double> body_[3], wave_[3], chamber_[kChambers][3];
  for (int a = 0; a < 3; ++a) {
    const double half = 0.5 * o.dims[a];
    body_[a].resize(o.dims[a]);
    wave_[a].resize(o.dims[a]);
    for (uint32_t i = 0; i < o.dims[a]; ++i) {
      const double p = (i + 0.5 - half) / (0.93 * half);
      body_[a][i] = p * p * p * p;
      const double t = (i + 0.5) / o.dims[a];
      wave_[a][i] = std::sin(2 * std::numbers::pi * (7.0 + a) * t + a);
      for (int c = 0; c < kChambers; ++c) {
        const double q = ((i + 0.5) / half - 1.0 - kCentre[c][a]) / kRadius[c][a];
        chamber_[c][a].push_back(q * q);
      }
    }
  }
  const double sharpness_ = std::min({o.dims[0], o.dims[1], o.dims[2]}) / 24.0;
  std::vector<uint8_t> out(size_t(o.dims[0]) * o.dims[1] * o.dims[2] * voxel_size(o.type));
  size_t index = 0;
  for (uint32_t z = 0; z < o.dims[2]; ++z)
    for (uint32_t y = 0; y < o.dims[1]; ++y) {
      const double body_yz = body_[1][y] + body_[2][z], wave_yz = wave_[1][y] * wave_[2][z];
      double chamber_yz[kChambers];
      for (int c = 0; c < kChambers; ++c) chamber_yz[c] = chamber_[c][1][y] + chamber_[c][2][z];
      for (uint32_t x = 0; x < o.dims[0]; ++x, ++index) {
        const double inside = std::clamp((1.0 - body_[0][x] - body_yz) * sharpness_, 0.0, 1.0);
        if (inside <= 0.0) {
          store_v1(o.type, 0.0, out.data(), index);
          continue;
        }
        double nearest = 1e9;
        for (int c = 0; c < kChambers; ++c) nearest = std::min(nearest, chamber_[c][0][x] + chamber_yz[c]);
        const double wall = std::clamp((nearest - 1.0) * sharpness_, 0.0, 1.0);
        const double tissue = 0.62 + 0.2 * wave_[0][x] * wave_yz;
        store_v1(o.type, inside * (wall * tissue + (1.0 - wall) * 0.12), out.data(), index);
      }
    }
  return out;
}

}  // namespace

// Every type, odd and tiny sizes (spans of one voxel, rows with no span), and one of 256^2 x 96
// whose surface transitions are several voxels wide (sharpness > 1 rounds to many levels).
TEST(Synth, HeartRowsEqualTheFirstVersionBitForBit) {
  const Dims sizes[] = {{1, 1, 1}, {2, 3, 5}, {7, 1, 9}, {64, 48, 40}, {97, 131, 33}, {256, 256, 96}, {333, 20, 24}};
  for (const Dims& d : sizes)
    for (VoxelType type : {VoxelType::UInt8, VoxelType::UInt16, VoxelType::Int16, VoxelType::Float32}) {
      if (d[0] * d[1] * d[2] > 4000000 && type != VoxelType::UInt8) continue;  // keep the test short
      SynthOptions o;
      o.shape = SynthShape::Heart;
      o.dims = d;
      o.type = type;
      const DenseVolume v = synth_volume(o);
      const std::vector<uint8_t> want = heart_v1(o);
      ASSERT_EQ(v.data.size(), want.size());
      const auto diff = std::mismatch(v.data.begin(), v.data.end(), want.begin());
      EXPECT_TRUE(diff.first == v.data.end())
          << format_dims(d) << " " << voxel_type_name(type) << ": first difference at byte "
          << (diff.first - v.data.begin());
    }
}

TEST(Synth, SpecParsesEveryOptionAndRoundTrips) {
  SynthOptions o = parse_synth_spec("synth:heart:8192x8192x8192:uint8");
  EXPECT_EQ(o.shape, SynthShape::Heart);
  EXPECT_EQ(o.dims, (Dims{8192, 8192, 8192}));
  EXPECT_EQ(o.type, VoxelType::UInt8);
  EXPECT_EQ(o.seed, 1u);
  o = parse_synth_spec("synth:blobs:30x20x10:seed=7:uint16:occupancy=0.25");
  EXPECT_EQ(o.shape, SynthShape::Blobs);
  EXPECT_EQ(o.type, VoxelType::UInt16);
  EXPECT_EQ(o.seed, 7u);
  EXPECT_EQ(o.occupancy, 0.25);
  const SynthOptions back = parse_synth_spec(synth_spec(o));
  EXPECT_EQ(back.dims, o.dims);
  EXPECT_EQ(back.type, o.type);
  EXPECT_EQ(back.seed, o.seed);
  EXPECT_EQ(back.occupancy, o.occupancy);
  EXPECT_EQ(parse_synth_spec("synth:noise:4x4x4").type, VoxelType::UInt8);
  EXPECT_TRUE(is_synth_spec("synth:x"));
  EXPECT_FALSE(is_synth_spec("./synth:x"));
  for (const char* bad : {"synth:", "synth:heart", "synth:heart:", "synth:lung:8x8x8", "synth:heart:8x8",
                          "synth:heart:0x8x8", "synth:heart:8x8x8:int7", "synth:heart:8x8x8:uint8:uint16",
                          "synth:heart:8x8x8:seed=-1", "synth:heart:8x8x8:seed=", "synth:heart:8x8x8:seed=99999999999999999999",
                          "synth:heart:8x8x8:occupancy=0.1", "synth:blobs:8x8x8:occupancy=1", "synth:blobs:8x8x8:occupancy=x",
                          "synth:heart:8x8x8:colour=red", "synth:heart:8x8x8:seed=1:seed=2"}) {
    try {
      parse_synth_spec(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("bad synthetic source"), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  }
}
