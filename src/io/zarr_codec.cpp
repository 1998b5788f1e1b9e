#include "io/zarr_codec.hpp"

#include <blosc.h>
#include <isa-l/crc.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <climits>
#include <cstring>

#include "util/error.hpp"

namespace sparsecast::zarr {
namespace {

void decode_zstd(const uint8_t* src, size_t size, uint8_t* dst, size_t expected, const std::string& what) {
  // A frame that declares another size is refused before decoding; ZSTD_decompress never writes
  // past `expected` (it fails with dstSize_tooSmall instead).
  const unsigned long long declared = ZSTD_getFrameContentSize(src, size);
  if (declared == ZSTD_CONTENTSIZE_ERROR) throw Error(what + " is not a zstd frame");
  if (declared != ZSTD_CONTENTSIZE_UNKNOWN && declared != expected)
    throw Error(what + " decodes to " + std::to_string(declared) + " bytes, not the chunk's " +
                std::to_string(expected));
  const size_t n = ZSTD_decompress(dst, expected, src, size);
  if (ZSTD_isError(n)) throw Error(what + " is corrupt (zstd: " + ZSTD_getErrorName(n) + ")");
  if (n != expected)
    throw Error(what + " decodes to " + std::to_string(n) + " bytes, not the chunk's " + std::to_string(expected));
}

void decode_zlib(const uint8_t* src, size_t size, uint8_t* dst, size_t expected, bool gzip, const std::string& what) {
  z_stream z{};
  // 15 + 16: gzip wrapper; 15: zlib wrapper. Either is refused in the other's place, as numcodecs does.
  if (inflateInit2(&z, gzip ? 15 + 16 : 15) != Z_OK) throw Error(what + ": zlib cannot start");
  size_t in_done = 0, out_done = 0;
  int rc = Z_OK;
  // avail_in/avail_out are 32-bit: fed in pieces so that chunks above 4 GiB do not wrap.
  while (rc == Z_OK) {
    z.next_in = const_cast<uint8_t*>(src + in_done);
    z.avail_in = uInt(std::min<size_t>(size - in_done, UINT_MAX));
    z.next_out = dst + out_done;
    z.avail_out = uInt(std::min<size_t>(expected - out_done, UINT_MAX));
    const uInt in_before = z.avail_in, out_before = z.avail_out;
    rc = inflate(&z, Z_NO_FLUSH);
    in_done += in_before - z.avail_in;
    out_done += out_before - z.avail_out;
    if (rc == Z_BUF_ERROR && out_done == expected) {
      // Output full but the stream goes on: more bytes than the chunk holds.
      inflateEnd(&z);
      throw Error(what + " decodes to more than the chunk's " + std::to_string(expected) + " bytes");
    }
    const bool progress = z.avail_in != in_before || z.avail_out != out_before;
    if (rc == Z_BUF_ERROR && (in_done == size || !progress)) break;  // truncated
    if (rc == Z_BUF_ERROR) rc = Z_OK;  // a 4 GiB piece used up: feed the next
  }
  inflateEnd(&z);
  if (rc != Z_STREAM_END) throw Error(what + " is corrupt or truncated (" + (gzip ? "gzip" : "zlib") + ")");
  if (out_done != expected)
    throw Error(what + " decodes to " + std::to_string(out_done) + " bytes, not the chunk's " +
                std::to_string(expected));
}

void decode_blosc(const uint8_t* src, size_t size, uint8_t* dst, size_t expected, const std::string& what) {
  size_t nbytes = 0;
  // blosc_cbuffer_validate checks the header's sizes against the buffer before anything is read.
  if (size < BLOSC_MIN_HEADER_LENGTH || blosc_cbuffer_validate(src, size, &nbytes) != 0)
    throw Error(what + " is not a valid blosc buffer");
  if (nbytes != expected)
    throw Error(what + " decodes to " + std::to_string(nbytes) + " bytes, not the chunk's " + std::to_string(expected));
  // One thread per call: the callers decode chunks in parallel already.
  const int n = blosc_decompress_ctx(src, dst, expected, 1);
  if (n < 0 || size_t(n) != expected) throw Error(what + " is corrupt (blosc)");
}

}  // namespace

std::string_view compressor_name(Compressor kind) {
  switch (kind) {
    case Compressor::None: return "none";
    case Compressor::Blosc: return "blosc";
    case Compressor::Zstd: return "zstd";
    case Compressor::Zlib: return "zlib";
    case Compressor::Gzip: return "gzip";
  }
  return "?";
}

void decode_chunk(const Codec& codec, const uint8_t* src, size_t size, uint8_t* dst, size_t expected,
                  const std::string& what) {
  switch (codec.kind) {
    case Compressor::None:
      if (size != expected)
        throw Error(what + " is " + std::to_string(size) + " bytes, not the chunk's " + std::to_string(expected));
      std::memcpy(dst, src, size);
      return;
    case Compressor::Zstd: return decode_zstd(src, size, dst, expected, what);
    case Compressor::Zlib: return decode_zlib(src, size, dst, expected, false, what);
    case Compressor::Gzip: return decode_zlib(src, size, dst, expected, true, what);
    case Compressor::Blosc: return decode_blosc(src, size, dst, expected, what);
  }
}

std::vector<uint8_t> encode_chunk(const Codec& codec, const uint8_t* src, size_t size) {
  std::vector<uint8_t> out;
  switch (codec.kind) {
    case Compressor::None:
      out.assign(src, src + size);
      return out;
    case Compressor::Zstd: {
      out.resize(ZSTD_compressBound(size));
      const size_t n = ZSTD_compress(out.data(), out.size(), src, size, codec.level);
      if (ZSTD_isError(n)) throw Error(std::string("zstd: ") + ZSTD_getErrorName(n));
      out.resize(n);
      return out;
    }
    case Compressor::Zlib:
    case Compressor::Gzip: {
      z_stream z{};
      if (deflateInit2(&z, codec.level, Z_DEFLATED, codec.kind == Compressor::Gzip ? 15 + 16 : 15, 8,
                       Z_DEFAULT_STRATEGY) != Z_OK)
        throw Error("zlib cannot start");
      out.resize(deflateBound(&z, uLong(size)) + 32);
      z.next_in = const_cast<uint8_t*>(src);
      z.avail_in = uInt(size);
      z.next_out = out.data();
      z.avail_out = uInt(out.size());
      const int rc = deflate(&z, Z_FINISH);
      deflateEnd(&z);
      if (rc != Z_STREAM_END) throw Error("zlib compression failed");
      out.resize(z.total_out);
      return out;
    }
    case Compressor::Blosc: {
      out.resize(size + BLOSC_MAX_OVERHEAD);
      const int n = blosc_compress_ctx(codec.level, codec.blosc_shuffle, codec.typesize, size, src, out.data(),
                                       out.size(), codec.blosc_cname.c_str(), codec.blosc_blocksize, 1);
      if (n <= 0) throw Error("blosc compression failed (compressor '" + codec.blosc_cname + "')");
      out.resize(size_t(n));
      return out;
    }
  }
  return out;
}

uint32_t crc32c(const uint8_t* data, size_t size) {
  // crc32_iscsi takes an int length and neither pre- nor post-inverts: standard CRC-32C is
  // ~crc32_iscsi(data, n, ~0) (check value 0xE3069283 for "123456789", tested).
  uint32_t crc = 0xFFFFFFFFu;
  while (size > 0) {
    const int n = int(std::min<size_t>(size, 1u << 30));
    crc = crc32_iscsi(const_cast<uint8_t*>(data), n, crc);
    data += n;
    size -= size_t(n);
  }
  return crc ^ 0xFFFFFFFFu;
}

SampleFormat parse_v2_dtype(const std::string& dtype, const std::string& what) {
  const auto bad = [&] {
    return Error(what + ": unsupported dtype \"" + dtype +
                 "\" (scalar integers and floats only: |u1 |i1 u2 i2 u4 i4 f4 f8 with < or >)");
  };
  if (dtype.size() != 3) throw bad();
  const char order = dtype[0], kind = dtype[1], bytes = dtype[2];
  if (order != '<' && order != '>' && order != '|') throw bad();
  SampleFormat f;
  f.big_endian = order == '>';
  if (kind == 'u' && bytes == '1') f.type = SampleType::U8;
  else if (kind == 'i' && bytes == '1') f.type = SampleType::I8;
  else if (kind == 'u' && bytes == '2') f.type = SampleType::U16;
  else if (kind == 'i' && bytes == '2') f.type = SampleType::I16;
  else if (kind == 'u' && bytes == '4') f.type = SampleType::U32;
  else if (kind == 'i' && bytes == '4') f.type = SampleType::I32;
  else if (kind == 'f' && bytes == '4') f.type = SampleType::F32;
  else if (kind == 'f' && bytes == '8') f.type = SampleType::F64;
  else throw bad();
  // '|' (no byte order) only for one-byte types, as numpy writes them.
  if (order == '|' && sample_size(f.type) != 1) throw bad();
  return f;
}

std::string v2_dtype(SampleType type) {
  switch (type) {
    case SampleType::U8: return "|u1";
    case SampleType::I8: return "|i1";
    case SampleType::U16: return "<u2";
    case SampleType::I16: return "<i2";
    case SampleType::U32: return "<u4";
    case SampleType::I32: return "<i4";
    case SampleType::F32: return "<f4";
    case SampleType::F64: return "<f8";
  }
  return "|u1";
}

SampleType parse_v3_data_type(const std::string& name, const std::string& what) {
  for (SampleType t : {SampleType::U8, SampleType::I8, SampleType::U16, SampleType::I16, SampleType::U32,
                       SampleType::I32, SampleType::F32, SampleType::F64})
    if (name == sample_type_name(t)) return t;
  throw Error(what + ": unsupported data_type \"" + name +
              "\" (uint8 int8 uint16 int16 uint32 int32 float32 float64)");
}

std::string v3_data_type(SampleType type) { return std::string(sample_type_name(type)); }

}  // namespace sparsecast::zarr
