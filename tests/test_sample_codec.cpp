// The shared sample-type conversion (io/sample_format) and the Zarr chunk codecs (io/zarr_codec).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>

#include "util/error.hpp"
#include "io/sample_format.hpp"
#include "io/zarr_codec.hpp"

namespace sparsecast {
namespace {

TEST(SampleFormat, WidensAndSwaps) {
  // int8 -> int16 exactly.
  const int8_t i8[3] = {-128, 0, 127};
  int16_t i16[3];
  convert_samples({SampleType::I8, false}, reinterpret_cast<const uint8_t*>(i8), 3, reinterpret_cast<uint8_t*>(i16));
  EXPECT_EQ(i16[0], -128);
  EXPECT_EQ(i16[2], 127);
  // Big-endian uint16, in place.
  uint8_t be[4] = {0x12, 0x34, 0xAB, 0xCD};
  convert_samples({SampleType::U16, true}, be, 2, be);
  uint16_t u16[2];
  std::memcpy(u16, be, 4);
  EXPECT_EQ(u16[0], 0x1234);
  EXPECT_EQ(u16[1], 0xABCD);
  // float64 -> float32, saturating beyond float's range; NaN stays NaN.
  const double f64[4] = {1.5, 1e300, -1e300, std::numeric_limits<double>::quiet_NaN()};
  float f32[4];
  convert_samples({SampleType::F64, false}, reinterpret_cast<const uint8_t*>(f64), 4, reinterpret_cast<uint8_t*>(f32));
  EXPECT_EQ(f32[0], 1.5f);
  EXPECT_EQ(f32[1], std::numeric_limits<float>::infinity());
  EXPECT_EQ(f32[2], -std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(f32[3]));
  EXPECT_EQ(voxel_type_for(SampleType::I32), VoxelType::Float32);
  EXPECT_FALSE(converts_exactly(SampleType::U32));
  EXPECT_TRUE(converts_exactly(SampleType::I8));
  // Scaled: slope * v + intercept as float32.
  const uint16_t raw[2] = {0, 1000};
  float scaled[2];
  convert_samples_scaled({SampleType::U16, false}, reinterpret_cast<const uint8_t*>(raw), 2, 0.5, -10.0,
                         reinterpret_cast<uint8_t*>(scaled));
  EXPECT_EQ(scaled[0], -10.0f);
  EXPECT_EQ(scaled[1], 490.0f);
}

TEST(ZarrCodec, Crc32cCheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(zarr::crc32c(reinterpret_cast<const uint8_t*>(s), 9), 0xE3069283u);
  EXPECT_EQ(zarr::crc32c(nullptr, 0), 0u);
}

TEST(ZarrCodec, EveryCompressorRoundTripsAndRefusesWrongSizes) {
  std::vector<uint8_t> data(70000);
  for (size_t i = 0; i < data.size(); ++i) data[i] = uint8_t((i * 7) ^ (i >> 5));
  for (auto kind : {zarr::Compressor::None, zarr::Compressor::Blosc, zarr::Compressor::Zstd, zarr::Compressor::Zlib,
                    zarr::Compressor::Gzip}) {
    SCOPED_TRACE(std::string(zarr::compressor_name(kind)));
    zarr::Codec codec;
    codec.kind = kind;
    codec.typesize = 2;
    const auto packed = zarr::encode_chunk(codec, data.data(), data.size());
    std::vector<uint8_t> back(data.size());
    zarr::decode_chunk(codec, packed.data(), packed.size(), back.data(), back.size(), "chunk 0");
    EXPECT_EQ(back, data);
    // A chunk that decodes to another size than the array's chunk shape says is refused, by name.
    std::vector<uint8_t> small(data.size() - 1);
    try {
      zarr::decode_chunk(codec, packed.data(), packed.size(), small.data(), small.size(), "chunk 0.1.2");
      FAIL() << "a chunk of the wrong size was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("chunk 0.1.2"), std::string::npos) << e.what();
    }
    // Truncated streams are refused (none: the size is wrong).
    if (packed.size() > 16) {
      EXPECT_THROW(zarr::decode_chunk(codec, packed.data(), packed.size() / 2, back.data(), back.size(), "c"), Error);
    }
  }
}

TEST(ZarrCodec, DtypeNames) {
  EXPECT_EQ(zarr::parse_v2_dtype(">u2", "a").type, SampleType::U16);
  EXPECT_TRUE(zarr::parse_v2_dtype(">u2", "a").big_endian);
  EXPECT_EQ(zarr::parse_v2_dtype("|u1", "a").type, SampleType::U8);
  EXPECT_THROW(zarr::parse_v2_dtype("|u2", "a"), Error);  // no byte order on a 2-byte type
  EXPECT_THROW(zarr::parse_v2_dtype("<c8", "a"), Error);
  EXPECT_THROW(zarr::parse_v2_dtype("<U10", "a"), Error);
  EXPECT_EQ(zarr::v2_dtype(SampleType::F32), "<f4");
  EXPECT_EQ(zarr::parse_v3_data_type("int16", "a"), SampleType::I16);
  EXPECT_THROW(zarr::parse_v3_data_type("complex64", "a"), Error);
}

}  // namespace
}  // namespace sparsecast
