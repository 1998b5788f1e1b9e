#pragma once
// Writes Zarr v3 arrays (plain chunks or sharding_indexed shards) for the tests and the fuzz seeds:
// python3-zarr 2.13 writes only v2. The layout follows the v3 core spec and the sharding codec:
// chunk keys "c/i/j/k" (or v2 keys "i.j.k"), a shard index of (offset, nbytes) little-endian u64
// pairs per inner chunk in C order, then its CRC-32C, at the start or end of the shard file.
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "io/zarr_codec.hpp"

namespace sparsecast::test_support {

struct V3Spec {
  std::vector<uint64_t> shape, chunk;  // chunk: the chunk grid (the shard shape when sharded)
  std::vector<uint64_t> inner;         // the inner chunk shape; empty: not sharded
  std::string data_type = "uint16";
  size_t sample = 2;                   // bytes per element
  zarr::Codec codec;                   // the compressor (None: bytes only)
  bool big_endian = false;
  bool transpose = false;              // a transpose codec reversing the axes (F order chunks)
  bool index_at_start = false;
  bool v2_keys = false;                // chunk_key_encoding v2 ("0.0.0") instead of default ("c/0/0/0")
  bool chunk_crc32c = false;           // a crc32c codec after the compressor (4 bytes per chunk)
  nlohmann::json fill = 0;
  uint64_t fill_bits = 0;              // the fill value as the stored sample (little-endian)
  // Units (inner chunks when sharded, else chunks) to leave unwritten, by their grid index.
  std::function<bool(const std::vector<uint64_t>&)> skip;
  std::vector<std::string> dimension_names;
};

inline std::vector<uint64_t> grid_of(const std::vector<uint64_t>& shape, const std::vector<uint64_t>& unit) {
  std::vector<uint64_t> g(shape.size());
  for (size_t k = 0; k < shape.size(); ++k) g[k] = (shape[k] + unit[k] - 1) / unit[k];
  return g;
}

// Calls f(index) for every index of `extent` in C order (last axis fastest).
inline void for_each_index(const std::vector<uint64_t>& extent, const std::function<void(const std::vector<uint64_t>&)>& f) {
  std::vector<uint64_t> i(extent.size(), 0);
  for (uint64_t e : extent)
    if (e == 0) return;
  while (true) {
    f(i);
    size_t k = extent.size();
    while (k > 0) {
      --k;
      if (++i[k] < extent[k]) break;
      i[k] = 0;
      if (k == 0) return;
    }
  }
}

inline void write_file(const std::filesystem::path& p, const std::vector<uint8_t>& bytes) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
}

inline nlohmann::json codec_json(const zarr::Codec& c, size_t sample) {
  switch (c.kind) {
    case zarr::Compressor::Zstd: return {{"name", "zstd"}, {"configuration", {{"level", c.level}, {"checksum", false}}}};
    case zarr::Compressor::Gzip: return {{"name", "gzip"}, {"configuration", {{"level", c.level}}}};
    case zarr::Compressor::Blosc:
      return {{"name", "blosc"},
              {"configuration", {{"cname", c.blosc_cname}, {"clevel", c.level}, {"shuffle", "shuffle"},
                                 {"typesize", sample}, {"blocksize", 0}}}};
    default: return nullptr;
  }
}

// Writes the array; returns the array's elements as a reader sees them (C order, little-endian
// samples, skipped units holding the fill value). `data` is C order, little-endian.
inline std::vector<uint8_t> write_v3_array(const std::filesystem::path& dir, const V3Spec& s, const std::vector<uint8_t>& data) {
  const size_t n = s.shape.size(), ss = s.sample;
  const std::vector<uint64_t> unit = s.inner.empty() ? s.chunk : s.inner;
  std::vector<uint8_t> expected = data;
  nlohmann::json chain = nlohmann::json::array();
  if (s.transpose) {
    std::vector<uint64_t> order;
    for (size_t k = n; k-- > 0;) order.push_back(k);
    chain.push_back({{"name", "transpose"}, {"configuration", {{"order", order}}}});
  }
  chain.push_back({{"name", "bytes"}, {"configuration", {{"endian", s.big_endian ? "big" : "little"}}}});
  if (s.codec.kind != zarr::Compressor::None) chain.push_back(codec_json(s.codec, ss));
  if (s.chunk_crc32c) chain.push_back({{"name", "crc32c"}});
  nlohmann::json codecs = chain;
  if (!s.inner.empty())
    codecs = nlohmann::json::array(
        {{{"name", "sharding_indexed"},
          {"configuration", {{"chunk_shape", s.inner}, {"codecs", chain},
                             {"index_codecs", {{{"name", "bytes"}, {"configuration", {{"endian", "little"}}}}, {{"name", "crc32c"}}}},
                             {"index_location", s.index_at_start ? "start" : "end"}}}}});
  nlohmann::json meta = {{"zarr_format", 3}, {"node_type", "array"}, {"shape", s.shape}, {"data_type", s.data_type},
                         {"chunk_grid", {{"name", "regular"}, {"configuration", {{"chunk_shape", s.chunk}}}}},
                         {"chunk_key_encoding", s.v2_keys ? nlohmann::json{{"name", "v2"}, {"configuration", {{"separator", "."}}}}
                                                          : nlohmann::json{{"name", "default"}, {"configuration", {{"separator", "/"}}}}},
                         {"fill_value", s.fill}, {"codecs", codecs}, {"attributes", nlohmann::json::object()}};
  if (!s.dimension_names.empty()) meta["dimension_names"] = s.dimension_names;
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "zarr.json") << meta.dump(2);

  std::vector<uint64_t> c_stride(n, 1);
  for (size_t k = n; k-- > 1;) c_stride[k - 1] = c_stride[k] * s.shape[k];
  uint64_t unit_elems = 1;
  for (uint64_t u : unit) unit_elems *= u;
  // One unit's encoded bytes (padding beyond the shape holds the fill value).
  const auto encode_unit = [&](const std::vector<uint64_t>& u) {
    std::vector<uint8_t> raw(unit_elems * ss);
    for (uint64_t e = 0; e < unit_elems; ++e) std::memcpy(&raw[e * ss], &s.fill_bits, ss);
    std::vector<uint64_t> estride(n, 1);  // element strides of the unit as stored
    if (s.transpose) for (size_t k = 1; k < n; ++k) estride[k] = estride[k - 1] * unit[k - 1];
    else for (size_t k = n; k-- > 1;) estride[k - 1] = estride[k] * unit[k];
    for_each_index(unit, [&](const std::vector<uint64_t>& i) {
      uint64_t src = 0, dst = 0;
      for (size_t k = 0; k < n; ++k) {
        const uint64_t g = u[k] * unit[k] + i[k];
        if (g >= s.shape[k]) return;
        src += g * c_stride[k];
        dst += i[k] * estride[k];
      }
      std::memcpy(&raw[dst * ss], &data[src * ss], ss);
    });
    if (s.big_endian)
      for (uint64_t e = 0; e < unit_elems; ++e) std::reverse(raw.begin() + e * ss, raw.begin() + (e + 1) * ss);
    auto encoded = zarr::encode_chunk(s.codec, raw.data(), raw.size());
    if (s.chunk_crc32c) {
      const uint32_t crc = zarr::crc32c(encoded.data(), encoded.size());
      for (int b = 0; b < 4; ++b) encoded.push_back(uint8_t(crc >> (8 * b)));
    }
    return encoded;
  };
  const auto key = [&](const std::vector<uint64_t>& c) {
    std::string k = s.v2_keys ? "" : "c";
    for (uint64_t v : c) k += (k.empty() ? "" : s.v2_keys ? "." : "/") + std::to_string(v);
    return k;
  };
  const auto fill_expected = [&](const std::vector<uint64_t>& u) {
    for_each_index(unit, [&](const std::vector<uint64_t>& i) {
      uint64_t src = 0;
      for (size_t k = 0; k < n; ++k) {
        const uint64_t g = u[k] * unit[k] + i[k];
        if (g >= s.shape[k]) return;
        src += g * c_stride[k];
      }
      std::memcpy(&expected[src * ss], &s.fill_bits, ss);
    });
  };
  for_each_index(grid_of(s.shape, s.chunk), [&](const std::vector<uint64_t>& c) {
    if (s.inner.empty()) {
      if (s.skip && s.skip(c)) return fill_expected(c);
      write_file(dir / key(c), encode_unit(c));
      return;
    }
    std::vector<uint64_t> ratio(n);
    for (size_t k = 0; k < n; ++k) ratio[k] = s.chunk[k] / s.inner[k];
    std::vector<uint8_t> body, index;
    std::vector<uint64_t> entries;
    for_each_index(ratio, [&](const std::vector<uint64_t>& i) {
      std::vector<uint64_t> u(n);
      for (size_t k = 0; k < n; ++k) u[k] = c[k] * ratio[k] + i[k];
      if (s.skip && s.skip(u)) {
        fill_expected(u);
        entries.push_back(UINT64_MAX);
        entries.push_back(UINT64_MAX);
        return;
      }
      const auto bytes = encode_unit(u);
      entries.push_back(body.size());
      entries.push_back(bytes.size());
      body.insert(body.end(), bytes.begin(), bytes.end());
    });
    const uint64_t index_bytes = entries.size() * 8 + 4;
    for (size_t e = 0; e < entries.size(); ++e) {
      uint64_t v = entries[e];
      if (s.index_at_start && e % 2 == 0 && v != UINT64_MAX) v += index_bytes;
      for (int b = 0; b < 8; ++b) index.push_back(uint8_t(v >> (8 * b)));
    }
    const uint32_t crc = zarr::crc32c(index.data(), index.size());
    for (int b = 0; b < 4; ++b) index.push_back(uint8_t(crc >> (8 * b)));
    std::vector<uint8_t> shard = s.index_at_start ? index : body;
    const auto& rest = s.index_at_start ? body : index;
    shard.insert(shard.end(), rest.begin(), rest.end());
    write_file(dir / key(c), shard);
  });
  return expected;
}

}  // namespace sparsecast::test_support
