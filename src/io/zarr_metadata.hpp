#pragma once
// The metadata of a Zarr array (v2 `.zarray`, v3 `zarr.json`, sharding included) and of an
// OME-Zarr multiscale group (v0.4 `.zattrs`, v0.5 `zarr.json` attributes.ome), parsed and checked
// in one place for the reader (zarr_open.cpp, zarr_source.cpp); the v2 compressor and the
// multiscales are also written here for the writer (convert/zarr_writer.cpp), so that both sides
// share one spelling. Arrays and the v2 compressor: zarr_metadata.cpp; multiscales:
// zarr_multiscales.cpp. Every size passes through core/checked.hpp; every JSON file through
// read_json_file / parse_json.
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/channel.hpp"
#include "io/sample_format.hpp"
#include "io/zarr_codec.hpp"

namespace sparsecast::zarr {

class ChunkStore;  // io/chunk_store.hpp

// Largest decoded chunk (or inner chunk of a shard) the reader accepts: one is held per thread.
inline constexpr uint64_t kMaxChunkBytes = uint64_t(1) << 30;
// Largest shard index read (16 bytes per inner chunk).
inline constexpr uint64_t kMaxShardIndexBytes = uint64_t(256) << 20;

struct ArrayMeta {
  std::string dir;        // the array's directory or URL (a key of its ChunkStore)
  std::string meta_file;  // .zarray or zarr.json
  int zarr_format = 2;
  std::vector<uint64_t> shape;
  std::vector<uint64_t> chunk;  // the chunk grid's shape (the shard shape when sharded)
  std::vector<uint64_t> unit;   // what one decode reads: the chunk, or the shard's inner chunk
  SampleFormat format;
  std::string dtype;  // as the file spells it ("<u2", "uint16")
  Codec codec;        // the one compressor of a chunk (inner chunk)
  bool unit_crc32c = false;  // a crc32c codec after the compressor (4 bytes at the end)
  // Element strides of a decoded unit, per array axis: C order, F order (v2 order "F") or a v3
  // transpose codec's permutation.
  std::vector<uint64_t> strides;
  double fill = 0;  // the fill value, exact for every supported type (integers up to 2^32)
  bool fill_given = true;  // false for a v2 fill_value of null (read as 0)
  // Chunk keys: prefix + (indices joined by separator); v2 "" and '.', v3 default "c" + sep.
  std::string key_prefix;
  char separator = '.';
  // Sharding (v3 sharding_indexed): index of 16-byte (offset, nbytes) entries per inner chunk in
  // C order, at the start or the end of the shard file, optionally followed by a CRC-32C.
  bool sharded = false;
  bool index_at_start = false, index_crc32c = false, index_big_endian = false;
  std::vector<uint64_t> ratio;  // inner chunks per shard, per axis
  std::vector<std::string> dimension_names;  // v3, optional

  size_t ndim() const { return shape.size(); }
  uint64_t unit_elements() const;
  // The relative file name of chunk (shard) grid position `index`.
  std::string chunk_key(const std::vector<uint64_t>& index) const;
};

// A Zarr v2 `compressor` (null or a numcodecs config): the kind is all that decoding needs, so
// only the id is read; an unknown id throws an Error naming `what`.
Codec parse_v2_compressor(const nlohmann::json& compressor, const std::string& what);
// The compressor as numcodecs writes it (get_config): null, or the id and the codec's parameters.
nlohmann::json v2_compressor_json(const Codec& codec);

// Reads the array at `dir` of `store` (a directory or URL holding .zarray or zarr.json with
// node_type "array"). Throws an Error naming the metadata file for anything unsupported or
// inconsistent.
ArrayMeta read_array_meta(ChunkStore& store, const std::string& dir);

// One OME-NGFF axis.
struct Axis {
  std::string name, type, unit;
};

struct Multiscale {
  std::string version;  // "0.4", "0.5", or "" when the file does not say
  std::string name;
  std::vector<Axis> axes;
  std::vector<std::string> paths;  // datasets[i].path
  // Per dataset: the scale and translation per axis, the dataset's transforms followed by the
  // multiscale's (NGFF: the latter apply after the former).
  std::vector<std::vector<double>> scale, translation;
  std::string type;          // the downsampling method ("mean", "max"), "" when not given
  nlohmann::json metadata;   // the multiscale's free "metadata" object, null when not given
};

// The first multiscale of an OME-Zarr group's attributes (`.zattrs` of v0.4, `attributes.ome` of
// v0.5, `attributes` of v0.5 drafts), or nullopt when it has none. `what` names the file.
std::optional<Multiscale> parse_multiscales(const nlohmann::json& attributes, const std::string& what);

// The group attributes holding `m` as its one multiscale, the inverse of parse_multiscales:
// version "0.4" gives {"multiscales": [...]} with the version inside, "0.5" gives
// {"ome": {"version": "0.5", "multiscales": [...]}}; each dataset's transformations are its scale
// then its translation (both per axis, as parsed); empty axis types and units, the type and a null
// metadata are left out.
nlohmann::json multiscales_attributes(const Multiscale& m);

// The attributes of the group or array at `dir` (.zattrs, or zarr.json's "attributes"), or an
// empty object; `node_type` is set to "group", "array" or "" from the metadata present.
nlohmann::json read_attributes(ChunkStore& store, const std::string& dir, std::string* node_type = nullptr);

// The first `count` (at most) channels of a group's `omero.channels` (OME-NGFF 0.4 attributes
// "omero", 0.5 "ome": {"omero"}): label as the name, color "RRGGBB", window start..end, active as
// visible. The omero block is transitional in NGFF and written loosely, so a field of the wrong
// kind (or a window with start >= end) is left out, not an error: the voxels are right without it.
std::vector<ChannelDisplay> omero_channels(const nlohmann::json& attributes, uint64_t count);
// The omero block for `channels` with their value ranges: label (channel_label), color "RRGGBB"
// (the channel's, else default_channel_color), window {start, end} (the channel's, else its range)
// within {min, max} (the range, widened to hold the window), active; rdefs model "color".
nlohmann::json omero_attributes(const std::vector<ChannelDisplay>& channels,
                                const std::vector<std::pair<double, double>>& ranges);

}  // namespace sparsecast::zarr
