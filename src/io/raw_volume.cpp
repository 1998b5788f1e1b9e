#include "io/raw_volume.hpp"

#include <filesystem>
#include <regex>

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

}  // namespace sparsecast
