#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "io/sample_format.hpp"

namespace sparsecast::zarr {

// The chunk compressors of Zarr v2 (numcodecs ids "blosc", "zstd", "zlib", "gzip", or none) and
// Zarr v3 ("zstd", "gzip", "blosc" codecs after "bytes"). One place encodes and decodes chunk
// bytes for the OME-Zarr reader and writer.
enum class Compressor : uint8_t { None, Blosc, Zstd, Zlib, Gzip };

struct Codec {
  Compressor kind = Compressor::None;
  int level = 3;                    // zstd / zlib / gzip level; blosc clevel
  std::string blosc_cname = "zstd"; // blosc's inner compressor: blosclz, lz4, lz4hc, zlib, zstd
  int blosc_shuffle = 1;            // 0 none, 1 byte shuffle, 2 bit shuffle
  size_t typesize = 1;              // bytes per sample (blosc's shuffle unit)
  size_t blosc_blocksize = 0;       // bytes per blosc block; 0: blosc picks (numcodecs' default)
};

std::string_view compressor_name(Compressor kind);  // "none", "blosc", "zstd", "zlib", "gzip"

// Decodes the stored chunk [src, src + size) into exactly `expected` bytes at dst. Anything else
// (an unknown frame, a truncated or corrupt stream, a different decoded size) throws an Error
// naming `what` (the file and chunk). Never writes past dst + expected, whatever the input says.
void decode_chunk(const Codec& codec, const uint8_t* src, size_t size, uint8_t* dst, size_t expected,
                  const std::string& what);
// Encodes `size` bytes; the result decodes with decode_chunk to the same bytes.
std::vector<uint8_t> encode_chunk(const Codec& codec, const uint8_t* src, size_t size);

// CRC-32C (Castagnoli), as the crc32c codec of Zarr v3 shard indexes stores it (ISA-L).
uint32_t crc32c(const uint8_t* data, size_t size);

// Zarr v2 dtype strings ("|u1", "<u2", ">i2", "<f4", "<f8", ...): throws an Error naming `what`
// for anything that is not a scalar integer or float sparsecast converts.
SampleFormat parse_v2_dtype(const std::string& dtype, const std::string& what);
std::string v2_dtype(SampleType type);  // little-endian ("|u1", "<u2", "<i2", "<f4", ...)
// Zarr v3 data_type names ("uint8", "int16", "float32", ...).
SampleType parse_v3_data_type(const std::string& name, const std::string& what);
std::string v3_data_type(SampleType type);

}  // namespace sparsecast::zarr
