#include "io/zarr_metadata.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"
#include "io/raw_volume.hpp"
#include "io/chunk_store.hpp"
#include "io/zarr_json.hpp"

namespace sparsecast::zarr {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;
using json_field::member;
using json_field::string_of;

// A metadata file the store said exists (gone since: "no such file").
json read_json(ChunkStore& store, const std::string& key) {
  std::optional<json> j = store.read_json(key);
  if (!j) throw Error("cannot open Zarr metadata '" + key + "': no such file");
  return std::move(*j);
}

uint64_t u64_of(const json& v, const std::string& what) {
  if (v.is_number_unsigned()) return v.get<uint64_t>();
  if (v.is_number_integer() && v.get<int64_t>() >= 0) return uint64_t(v.get<int64_t>());
  throw Error(what + " is not a non-negative integer");
}

std::vector<uint64_t> u64_list(const json& v, const std::string& what) {
  if (!v.is_array()) throw Error(what + " is not a list");
  std::vector<uint64_t> out;
  for (size_t i = 0; i < v.size(); ++i) out.push_back(u64_of(v[i], what + "[" + std::to_string(i) + "]"));
  return out;
}

// A fill value as the exact double of the sample (every supported type fits: integers are at
// most 32 bits). Floats may be "NaN", "Infinity", "-Infinity" or (v3) a hex bit pattern.
double parse_fill(const json& v, SampleType type, const std::string& what) {
  const bool is_float = type == SampleType::F32 || type == SampleType::F64;
  if (v.is_string()) {
    const std::string s = v.get<std::string>();
    if (!is_float) throw Error(what + " fill_value \"" + s + "\" is not an integer");
    if (s == "NaN") return std::numeric_limits<double>::quiet_NaN();
    if (s == "Infinity") return std::numeric_limits<double>::infinity();
    if (s == "-Infinity") return -std::numeric_limits<double>::infinity();
    const size_t digits = type == SampleType::F32 ? 8 : 16;
    if (s.size() == digits + 2 && s[0] == '0' && s[1] == 'x' &&
        s.find_first_not_of("0123456789abcdefABCDEF", 2) == std::string::npos) {
      const uint64_t bits = std::stoull(s.substr(2), nullptr, 16);
      if (type == SampleType::F32) {
        float f;
        const uint32_t b = uint32_t(bits);
        std::memcpy(&f, &b, 4);
        return f;
      }
      double d;
      std::memcpy(&d, &bits, 8);
      return d;
    }
    throw Error(what + " fill_value \"" + s + "\" is not a number");
  }
  if (v.is_boolean()) return v.get<bool>() ? 1 : 0;
  if (!v.is_number()) throw Error(what + " fill_value is not a number");
  const double d = v.get<double>();
  // A finite float32 fill beyond float32's range would make the later float conversion undefined.
  if (type == SampleType::F32 && std::isfinite(d) && std::fabs(d) > double(std::numeric_limits<float>::max()))
    throw Error(what + " fill_value " + v.dump() + " is not a float32");
  if (is_float) return d;
  double lo = 0, hi = 0;
  switch (type) {
    case SampleType::U8: hi = 255; break;
    case SampleType::I8: lo = -128; hi = 127; break;
    case SampleType::U16: hi = 65535; break;
    case SampleType::I16: lo = -32768; hi = 32767; break;
    case SampleType::U32: hi = 4294967295.0; break;
    case SampleType::I32: lo = -2147483648.0; hi = 2147483647.0; break;
    default: break;
  }
  if (!(d >= lo && d <= hi) || d != std::floor(d))
    throw Error(what + " fill_value " + v.dump() + " is not a " + std::string(sample_type_name(type)));
  return d;
}

std::vector<uint64_t> c_strides(const std::vector<uint64_t>& shape) {
  std::vector<uint64_t> s(shape.size(), 1);
  // Each stride is a product of chunk dimensions, at most unit_elements(), which check_shapes
  // bounds by kMaxChunkBytes; for a chunk it then refuses, a wrapped (unsigned) stride is never used.
  for (size_t k = shape.size(); k-- > 1;) s[k - 1] = s[k] * shape[k];
  return s;
}

std::string codec_name(const json& c, const std::string& what) {
  if (c.is_string()) return c.get<std::string>();
  return string_of(member(c, "name", what + " codec"), what + " codec name");
}

const json& codec_config(const json& c) {
  static const json empty = json::object();
  return c.is_object() && c.contains("configuration") && c["configuration"].is_object() ? c["configuration"] : empty;
}

bool big_endian_of(const json& config, const std::string& what) {
  if (!config.contains("endian")) return false;
  const std::string e = string_of(config["endian"], what + " endian");
  if (e != "little" && e != "big") throw Error(what + ": endian \"" + e + "\" is not little or big");
  return e == "big";
}

void parse_codecs(ArrayMeta& m, const json& codecs, bool inner, const std::string& what);

void parse_sharding(ArrayMeta& m, const json& config, const std::string& what) {
  m.sharded = true;
  m.unit = u64_list(member(config, "chunk_shape", what + " sharding_indexed"), what + " sharding chunk_shape");
  if (m.unit.size() != m.ndim())
    throw Error(what + ": the sharding chunk_shape has " + std::to_string(m.unit.size()) + " dimensions, the array " +
                std::to_string(m.ndim()));
  parse_codecs(m, member(config, "codecs", what + " sharding_indexed"), true, what);
  const json& index = member(config, "index_codecs", what + " sharding_indexed");
  if (!index.is_array()) throw Error(what + ": index_codecs is not a list");
  bool bytes = false;
  for (const json& c : index) {
    const std::string name = codec_name(c, what);
    if (name == "bytes" && !bytes) {
      bytes = true;
      m.index_big_endian = big_endian_of(codec_config(c), what);
    } else if (name == "crc32c" && bytes && !m.index_crc32c) {
      m.index_crc32c = true;
    } else {
      throw Error(what + ": shard index codec \"" + name + "\" is not supported (bytes, then crc32c)");
    }
  }
  if (!bytes) throw Error(what + ": the shard index_codecs have no bytes codec");
  const std::string location = config.contains("index_location") ? string_of(config["index_location"], what) : "end";
  if (location != "start" && location != "end")
    throw Error(what + ": index_location \"" + location + "\" is not start or end");
  m.index_at_start = location == "start";
}

// The codec chain: array->array (transpose), one array->bytes (bytes, or sharding_indexed outside
// a shard), then bytes->bytes (one compressor, a crc32c last).
void parse_codecs(ArrayMeta& m, const json& codecs, bool inner, const std::string& what) {
  if (!codecs.is_array()) throw Error(what + ": codecs is not a list");
  bool to_bytes = false, compressor = false, crc = false;
  std::vector<uint64_t> order;
  for (const json& c : codecs) {
    const std::string name = codec_name(c, what);
    const json& config = codec_config(c);
    if (crc) throw Error(what + ": codec \"" + name + "\" after crc32c is not supported");
    if (name == "transpose") {
      if (to_bytes || !order.empty()) throw Error(what + ": transpose must come once, before bytes");
      const json& o = member(config, "order", what + " transpose");
      if (o.is_string() && (o == "C" || o == "F")) {
        for (size_t k = 0; k < m.ndim(); ++k) order.push_back(o == "C" ? k : m.ndim() - 1 - k);
      } else {
        order = u64_list(o, what + " transpose order");
      }
      std::vector<bool> seen(m.ndim(), false);
      if (order.size() != m.ndim()) throw Error(what + ": the transpose order does not list every axis once");
      for (uint64_t a : order) {
        if (a >= m.ndim() || seen[a]) throw Error(what + ": the transpose order does not list every axis once");
        seen[a] = true;
      }
    } else if (name == "bytes" || name == "endian") {
      if (to_bytes) throw Error(what + ": two array-to-bytes codecs");
      to_bytes = true;
      m.format.big_endian = big_endian_of(config, what);
    } else if (name == "sharding_indexed") {
      if (inner) throw Error(what + ": nested sharding is not supported");
      if (to_bytes) throw Error(what + ": two array-to-bytes codecs");
      if (!order.empty()) throw Error(what + ": a transpose of whole shards is not supported");
      to_bytes = true;
      parse_sharding(m, config, what);
    } else if (name == "zstd" || name == "gzip" || name == "blosc") {
      if (!to_bytes) throw Error(what + ": codec \"" + name + "\" before the bytes codec");
      if (m.sharded && !inner) throw Error(what + ": a compressor of whole shards is not supported");
      if (compressor) throw Error(what + ": more than one compressor is not supported");
      compressor = true;
      m.codec.kind = name == "zstd" ? Compressor::Zstd : name == "gzip" ? Compressor::Gzip : Compressor::Blosc;
    } else if (name == "crc32c") {
      if (!to_bytes) throw Error(what + ": codec crc32c before the bytes codec");
      if (m.sharded && !inner) throw Error(what + ": a crc32c of whole shards is not supported");
      crc = true;
      m.unit_crc32c = true;
    } else {
      throw Error(what + ": codec \"" + name +
                  "\" is not supported (bytes, transpose, zstd, gzip, blosc, crc32c, sharding_indexed)");
    }
  }
  if (!to_bytes) throw Error(what + ": the codecs have no bytes codec");
  if (m.sharded && !inner) return;  // the inner chain set the unit's layout
  if (!m.sharded) m.unit = m.chunk;
  if (order.empty()) {
    m.strides = c_strides(m.unit);
  } else {
    // The encoded array has axis j = original axis order[j], in C order.
    std::vector<uint64_t> encoded(m.ndim());
    for (size_t j = 0; j < m.ndim(); ++j) encoded[j] = m.unit[order[j]];
    const auto es = c_strides(encoded);
    m.strides.assign(m.ndim(), 0);
    for (size_t j = 0; j < m.ndim(); ++j) m.strides[order[j]] = es[j];
  }
}

// Checks shared by v2 and v3, after parsing.
void check_shapes(ArrayMeta& m, const std::string& what) {
  if (m.ndim() < 2 || m.ndim() > 5)
    throw Error(what + ": " + std::to_string(m.ndim()) + " dimensions (2 to 5 are supported)");
  if (m.chunk.size() != m.ndim())
    throw Error(what + ": the chunk shape has " + std::to_string(m.chunk.size()) + " dimensions, the shape " +
                std::to_string(m.ndim()));
  for (size_t k = 0; k < m.ndim(); ++k) {
    if (m.shape[k] == 0) throw Error(what + ": the shape has a zero dimension");
    if (m.chunk[k] == 0 || m.unit[k] == 0) throw Error(what + ": the chunk shape has a zero dimension");
  }
  const uint64_t bytes = checked::mul(m.unit_elements(), sample_size(m.format.type), what + ": a chunk",
                                      kMaxChunkBytes);
  (void)bytes;
  m.codec.typesize = sample_size(m.format.type);
  if (m.sharded) {
    uint64_t inner = 1;
    m.ratio.resize(m.ndim());
    for (size_t k = 0; k < m.ndim(); ++k) {
      if (m.chunk[k] % m.unit[k] != 0)
        throw Error(what + ": the shard shape is not a multiple of the inner chunk shape on axis " + std::to_string(k));
      m.ratio[k] = m.chunk[k] / m.unit[k];
      inner = checked::mul(inner, m.ratio[k], what + ": the shard index", kMaxShardIndexBytes / 16);
    }
  }
}

ArrayMeta read_v2(ChunkStore& store, const std::string& dir) {
  ArrayMeta m;
  m.dir = dir;
  m.meta_file = store.join(dir, ".zarray");
  const std::string what = "'" + m.meta_file + "'";
  const json j = read_json(store, m.meta_file);
  if (!j.is_object()) throw Error(what + " is not a JSON object");
  if (u64_of(member(j, "zarr_format", what), what + " zarr_format") != 2) throw Error(what + ": zarr_format is not 2");
  m.shape = u64_list(member(j, "shape", what), what + " shape");
  m.chunk = u64_list(member(j, "chunks", what), what + " chunks");
  m.unit = m.chunk;
  m.dtype = string_of(member(j, "dtype", what), what + " dtype");
  m.format = parse_v2_dtype(m.dtype, what);
  m.codec = parse_v2_compressor(member(j, "compressor", what), what);
  if (j.contains("filters") && !j["filters"].is_null() && !(j["filters"].is_array() && j["filters"].empty())) {
    std::string ids;
    if (j["filters"].is_array())
      for (const json& f : j["filters"])
        ids += (ids.empty() ? "" : ", ") + (f.is_object() && f.contains("id") ? f["id"].dump() : f.dump());
    throw Error(what + ": filters (" + ids + ") are not supported");
  }
  const json& fill = member(j, "fill_value", what);
  m.fill_given = !fill.is_null();
  m.fill = fill.is_null() ? 0 : parse_fill(fill, m.format.type, what);
  const std::string order = j.contains("order") ? string_of(j["order"], what + " order") : "C";
  if (order != "C" && order != "F") throw Error(what + ": order \"" + order + "\" is not C or F");
  const std::string sep = j.contains("dimension_separator") ? string_of(j["dimension_separator"], what) : ".";
  if (sep != "." && sep != "/") throw Error(what + ": dimension_separator \"" + sep + "\" is not . or /");
  m.separator = sep[0];
  check_shapes(m, what);  // before the strides: their products are bounded by the chunk check
  m.strides = c_strides(m.unit);
  if (order == "F") {
    m.strides.assign(m.ndim(), 1);
    for (size_t k = 1; k < m.ndim(); ++k) m.strides[k] = m.strides[k - 1] * m.unit[k - 1];
  }
  return m;
}

ArrayMeta read_v3(const std::string& dir, const std::string& file, const json& j) {
  ArrayMeta m;
  m.dir = dir;
  m.meta_file = file;
  m.zarr_format = 3;
  const std::string what = "'" + m.meta_file + "'";
  m.shape = u64_list(member(j, "shape", what), what + " shape");
  m.dtype = string_of(member(j, "data_type", what), what + " data_type");
  m.format.type = parse_v3_data_type(m.dtype, what);
  const json& grid = member(j, "chunk_grid", what);
  if (string_of(member(grid, "name", what + " chunk_grid"), what + " chunk_grid name") != "regular")
    throw Error(what + ": chunk_grid " + grid["name"].dump() + " is not supported (regular)");
  m.chunk = u64_list(member(member(grid, "configuration", what + " chunk_grid"), "chunk_shape", what + " chunk_grid"),
                     what + " chunk_shape");
  if (m.chunk.size() != m.shape.size() || m.shape.size() < 2 || m.shape.size() > 5) {
    m.unit = m.chunk;
    check_shapes(m, what);  // throws the dimension-count error
  }
  m.separator = '/';
  m.key_prefix = "c";
  if (j.contains("chunk_key_encoding")) {
    const json& e = j["chunk_key_encoding"];
    const std::string name = string_of(member(e, "name", what + " chunk_key_encoding"), what + " chunk_key_encoding");
    if (name == "v2") {
      m.key_prefix.clear();
      m.separator = '.';
    } else if (name != "default") {
      throw Error(what + ": chunk_key_encoding \"" + name + "\" is not supported (default, v2)");
    }
    const json& config = codec_config(e);
    if (config.contains("separator")) {
      const std::string sep = string_of(config["separator"], what + " separator");
      if (sep != "." && sep != "/") throw Error(what + ": separator \"" + sep + "\" is not . or /");
      m.separator = sep[0];
    }
  }
  if (j.contains("storage_transformers") && !(j["storage_transformers"].is_array() && j["storage_transformers"].empty()))
    throw Error(what + ": storage_transformers are not supported");
  m.fill = parse_fill(member(j, "fill_value", what), m.format.type, what);
  parse_codecs(m, member(j, "codecs", what), false, what);
  if (m.sharded && m.strides.empty()) throw Error(what + ": the shard's inner codecs have no bytes codec");
  if (j.contains("dimension_names") && j["dimension_names"].is_array())
    for (const json& n : j["dimension_names"]) m.dimension_names.push_back(n.is_string() ? n.get<std::string>() : "");
  check_shapes(m, what);
  return m;
}

}  // namespace

uint64_t ArrayMeta::unit_elements() const {
  uint64_t n = 1;
  for (uint64_t u : unit) n = checked::mul(n, u, "'" + meta_file + "': a chunk", kMaxChunkBytes);
  return n;
}

std::string ArrayMeta::chunk_key(const std::vector<uint64_t>& index) const {
  std::string key = key_prefix;
  for (size_t k = 0; k < index.size(); ++k) {
    if (!key.empty()) key += separator;
    key += std::to_string(index[k]);
  }
  return key;
}

Codec parse_v2_compressor(const json& c, const std::string& what) {
  Codec codec;
  if (c.is_null()) return codec;
  const std::string id = string_of(member(c, "id", what + " compressor"), what + " compressor id");
  if (id == "blosc") codec.kind = Compressor::Blosc;
  else if (id == "zstd") codec.kind = Compressor::Zstd;
  else if (id == "zlib") codec.kind = Compressor::Zlib;
  else if (id == "gzip") codec.kind = Compressor::Gzip;
  else throw Error(what + ": compressor \"" + id + "\" is not supported (blosc, zstd, zlib, gzip or null)");
  return codec;
}

nlohmann::json v2_compressor_json(const Codec& c) {
  switch (c.kind) {  // as numcodecs writes them (get_config)
    case Compressor::None: return nullptr;
    case Compressor::Blosc:
      return {{"id", "blosc"},      {"cname", c.blosc_cname},        {"clevel", c.level},
              {"shuffle", c.blosc_shuffle}, {"blocksize", c.blosc_blocksize}};
    case Compressor::Zstd: return {{"id", "zstd"}, {"level", c.level}};
    case Compressor::Zlib: return {{"id", "zlib"}, {"level", c.level}};
    case Compressor::Gzip: return {{"id", "gzip"}, {"level", c.level}};
  }
  return nullptr;
}

ArrayMeta read_array_meta(ChunkStore& store, const std::string& path) {
  store.prefetch_node({path});  // the probes below at once (a URL), not one round trip each
  const std::string file = store.join(path, "zarr.json");
  if (store.exists(file)) {
    const json j = read_json(store, file);
    const std::string what = "'" + file + "'";
    if (!j.is_object()) throw Error(what + " is not a JSON object");
    if (u64_of(member(j, "zarr_format", what), what + " zarr_format") != 3) throw Error(what + ": zarr_format is not 3");
    if (string_of(member(j, "node_type", what), what + " node_type") != "array")
      throw Error(what + " is not an array (node_type " + j["node_type"].dump() + ")");
    return read_v3(path, file, j);
  }
  if (store.exists(store.join(path, ".zarray"))) return read_v2(store, path);
  throw Error("'" + path + "' is not a Zarr array (no .zarray or zarr.json)");
}

nlohmann::json read_attributes(ChunkStore& store, const std::string& path, std::string* node_type) {
  if (node_type) node_type->clear();
  store.prefetch_node({path});
  const std::string v3 = store.join(path, "zarr.json");
  if (store.exists(v3)) {
    const json j = read_json(store, v3);
    if (!j.is_object()) throw Error("'" + v3 + "' is not a JSON object");
    if (node_type && j.contains("node_type") && j["node_type"].is_string()) *node_type = j["node_type"].get<std::string>();
    return j.contains("attributes") && j["attributes"].is_object() ? j["attributes"] : json::object();
  }
  if (node_type)
    *node_type = store.exists(store.join(path, ".zarray")) ? "array"
                 : store.exists(store.join(path, ".zgroup")) ? "group" : "";
  const std::string attrs = store.join(path, ".zattrs");
  if (!store.exists(attrs)) return json::object();
  const json j = read_json(store, attrs);
  if (!j.is_object()) throw Error("'" + attrs + "' is not a JSON object");
  return j;
}

namespace {

// A colour "RRGGBB" (hex, as OME-NGFF's omero writes it) in 0..1, or nullopt.
std::optional<Vec3> hex_color(const std::string& text) {
  std::string t = text;
  if (!t.empty() && t[0] == '#') t.erase(0, 1);
  if (t.size() != 6 || !std::all_of(t.begin(), t.end(), [](char c) { return std::isxdigit(uint8_t(c)); }))
    return std::nullopt;
  const unsigned long v = std::stoul(t, nullptr, 16);
  return Vec3{double((v >> 16) & 255) / 255, double((v >> 8) & 255) / 255, double(v & 255) / 255};
}

}  // namespace

// The first `count` (at most) entries of the group's omero.channels (OME-NGFF 0.4 "omero", 0.5
// "ome": {"omero"}): label, color, window start..end, active. The omero block is transitional
// in NGFF and written loosely, so a field of the wrong kind (or a window with start >= end) is
// left out, not an error: the voxels are right without it.
std::vector<ChannelDisplay> omero_channels(const nlohmann::json& attributes, uint64_t count) {
  std::vector<ChannelDisplay> out;
  if (!attributes.is_object()) return out;
  const nlohmann::json* omero = nullptr;
  if (attributes.contains("omero")) omero = &attributes["omero"];
  else if (attributes.contains("ome") && attributes["ome"].is_object() && attributes["ome"].contains("omero"))
    omero = &attributes["ome"]["omero"];
  if (!omero || !omero->is_object() || !omero->contains("channels") || !(*omero)["channels"].is_array()) return out;
  const nlohmann::json& list = (*omero)["channels"];
  const auto number = [](const nlohmann::json& o, const char* key, double& v) {
    if (!o.contains(key) || !o[key].is_number()) return false;
    v = o[key].get<double>();
    return std::isfinite(v);
  };
  for (size_t c = 0; c < list.size() && c < count; ++c) {
    const nlohmann::json& e = list[c];
    ChannelDisplay d;
    if (e.is_object()) {
      if (e.contains("label") && e["label"].is_string()) d.name = e["label"].get<std::string>();
      if (e.contains("color") && e["color"].is_string()) d.color = hex_color(e["color"].get<std::string>());
      double lo = 0, hi = 0;
      if (e.contains("window") && e["window"].is_object() && number(e["window"], "start", lo) &&
          number(e["window"], "end", hi) && lo < hi)
        d.window = std::pair{lo, hi};
      if (e.contains("active") && e["active"].is_boolean()) d.visible = e["active"].get<bool>();
    }
    out.push_back(std::move(d));
  }
  return out;
}

nlohmann::json omero_attributes(const std::vector<ChannelDisplay>& channels,
                                const std::vector<std::pair<double, double>>& ranges) {
  nlohmann::json list = nlohmann::json::array();
  const uint32_t C = uint32_t(channels.size());
  for (uint32_t c = 0; c < C; ++c) {
    const ChannelDisplay& d = channels[c];
    const auto range = ranges.at(c);
    const auto window = d.window.value_or(range);
    const Vec3 color = d.color.value_or(default_channel_color(c, C));
    char hex[8];
    // Components are in [0, 1] (decode_channels, default_channel_color): 0..255 after rounding.
    std::snprintf(hex, sizeof hex, "%02X%02X%02X", unsigned(std::lround(color.x * 255)),
                  unsigned(std::lround(color.y * 255)), unsigned(std::lround(color.z * 255)));
    list.push_back({{"label", channel_label(d, c)},
                    {"color", hex},
                    {"window", {{"start", window.first}, {"end", window.second},
                                {"min", std::min(range.first, window.first)},
                                {"max", std::max(range.second, window.second)}}},
                    {"active", d.visible}});
  }
  return {{"channels", list}, {"rdefs", {{"model", "color"}}}};
}

}  // namespace sparsecast::zarr
