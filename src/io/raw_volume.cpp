#include "io/raw_volume.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <regex>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast {

// Only a regular file has a size to check dims against: not a directory, /dev/zero or a FIFO
// (whose open would block).
void require_regular_file(const std::string& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  // A symlink loop or a directory without search permission: say so, not "does not exist".
  if (ec && ec != std::errc::no_such_file_or_directory) throw Error("cannot open '" + path + "': " + ec.message());
  if (!std::filesystem::exists(status)) throw Error("input '" + path + "' does not exist");
  if (!std::filesystem::is_regular_file(status))
    throw Error("input '" + path + "' is not a regular file (a directory or a device)");
}

std::optional<RawNameInfo> parse_raw_name(const std::string& path) {
  const std::string name = std::filesystem::path(path).filename().string();
  static const std::regex pattern("_([0-9]+)x([0-9]+)x([0-9]+)_(uint8|uint16|int16|float32)");
  std::smatch match;
  if (!std::regex_search(name, match, pattern)) return std::nullopt;
  try {
    RawNameInfo info;
    info.dims = parse_dims(match[1].str() + "x" + match[2].str() + "x" + match[3].str());
    info.type = parse_voxel_type(match[4].str());
    return info;
  } catch (const Error&) {
    return std::nullopt;
  }
}

DenseVolume read_raw_volume(const std::string& path, const RawReadOptions& options,
                            size_t* replaced_non_finite) {
  require_regular_file(path);
  const auto from_name = parse_raw_name(path);
  DenseVolume volume;
  if (options.dims) {
    volume.info.dims = *options.dims;
  } else if (from_name) {
    volume.info.dims = from_name->dims;
  } else {
    throw Error("raw input '" + path + "' needs --dims WxHxD (or a name like vol_256x256x256_uint8.raw)");
  }
  if (options.type) {
    volume.info.type = *options.type;
  } else if (from_name) {
    volume.info.type = from_name->type;
  } else {
    throw Error("raw input '" + path + "' needs --type uint8|uint16|int16|float32");
  }
  volume.info.spacing = options.spacing;
  const std::string what = format_dims(volume.info.dims) + " " + std::string(voxel_type_name(volume.info.type));
  // Checked, so that the product cannot wrap (and byte_size() below is exact once this passes).
  const uint64_t expected = checked::volume_bytes(volume.info.dims, volume.info.type, "'" + path + "': " + what);
  std::error_code ec;
  const auto file_bytes = std::filesystem::file_size(path, ec);
  if (ec) throw Error("cannot read the size of '" + path + "'");
  if (file_bytes != expected)
    throw Error("'" + path + "' is " + std::to_string(file_bytes) + " bytes but " + what + " needs " +
                std::to_string(expected) + " bytes");
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!file) throw Error("cannot open '" + path + "'");
  volume.data.resize(volume.info.byte_size());
  if (std::fread(volume.data.data(), 1, volume.data.size(), file.get()) != volume.data.size())
    throw Error("'" + path + "' is truncated or unreadable");

  const size_t replaced = replace_non_finite(volume);
  if (replaced_non_finite) *replaced_non_finite = replaced;
  return volume;
}

}  // namespace sparsecast
