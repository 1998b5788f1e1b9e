#pragma once
// Every JSON document the program reads from a user (scene files, transfer-function and 2D
// transfer-function files, a brick file's metadata) goes through here: bounded in size and
// nesting before nlohmann::json sees it (its parser and copies recurse per level, so 100,000
// nested '[' overflowed the stack), with numbers outside double range a clean error that names
// the key instead of "[json.exception.out_of_range.406]".
#include <nlohmann/json.hpp>
#include <string>

namespace sparsecast {

inline constexpr size_t kMaxJsonBytes = size_t(16) << 20;
inline constexpr unsigned kMaxJsonDepth = 64;

// The text of a JSON file: a regular file of at most kMaxJsonBytes, else an Error that says
// "what 'path': ..." (a directory, a missing file, /dev/zero).
std::string read_json_file(const std::string& path, const std::string& what);

// Parses `text`; an Error "where: ..." for nesting deeper than kMaxJsonDepth, text larger than
// kMaxJsonBytes, a number outside double range (naming its key) or invalid JSON (naming the byte).
nlohmann::json parse_json(const std::string& text, const std::string& where);

}  // namespace sparsecast
