#include "util/json_input.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "util/error.hpp"

namespace sparsecast {
namespace {

// One pass over the text as JSON tokens, enough to bound the nesting and to check each number
// against double range before the real parser runs. Syntax errors are left to nlohmann (this
// scanner only needs to find strings, brackets and numbers correctly in valid JSON, and to stay
// bounded on anything else).
void prescan(const std::string& text, const std::string& where) {
  std::vector<std::string> keys{""};  // innermost key per open bracket
  size_t i = 0;
  const size_t n = text.size();
  std::string last_string;
  while (i < n) {
    const char c = text[i];
    if (c == '"') {
      const size_t start = ++i;
      while (i < n && text[i] != '"') i += text[i] == '\\' ? 2 : 1;
      last_string = text.substr(start, std::min(i, n) - start);
      ++i;
      size_t j = i;
      while (j < n && (text[j] == ' ' || text[j] == '\t' || text[j] == '\n' || text[j] == '\r')) ++j;
      if (j < n && text[j] == ':') keys.back() = last_string;
    } else if (c == '[' || c == '{') {
      if (keys.size() > kMaxJsonDepth)
        throw Error(where + ": JSON nested deeper than " + std::to_string(kMaxJsonDepth) + " levels (byte " +
                    std::to_string(i + 1) + ")");
      keys.push_back(c == '[' ? keys.back() : "");
      ++i;
    } else if (c == ']' || c == '}') {
      if (keys.size() > 1) keys.pop_back();
      ++i;
    } else if (c == '-' || (c >= '0' && c <= '9')) {
      const size_t start = i;
      while (i < n && (text[i] == '-' || text[i] == '+' || text[i] == '.' || text[i] == 'e' || text[i] == 'E' ||
                       (text[i] >= '0' && text[i] <= '9')))
        ++i;
      const std::string number = text.substr(start, i - start);
      errno = 0;
      const double v = std::strtod(number.c_str(), nullptr);
      if (std::isinf(v))
        throw Error(where + ": number " + number.substr(0, 32) + (keys.back().empty() ? "" : " (key '" + keys.back() + "')") +
                    " is outside the range of a double");
    } else {
      ++i;
    }
  }
}

}  // namespace

std::string read_json_file(const std::string& path, const std::string& what) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (!std::filesystem::exists(status)) throw Error("cannot open " + what + " '" + path + "': no such file");
  // Pipes (--tf <(generate), /dev/stdin) are read; a directory is not JSON.
  if (std::filesystem::is_directory(status)) throw Error(what + " '" + path + "' is a directory");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open " + what + " '" + path + "'");
  // Read in 64 KiB pieces, at most kMaxJsonBytes + 1 bytes whatever the file claims (/dev/zero
  // never ends); a small file costs a small buffer.
  std::string text;
  char piece[65536];
  while (text.size() <= kMaxJsonBytes && in.read(piece, sizeof piece).gcount() > 0)
    text.append(piece, size_t(in.gcount()));
  if (text.size() > kMaxJsonBytes)
    throw Error(what + " '" + path + "' is larger than " + std::to_string(kMaxJsonBytes >> 20) + " MiB (at most " +
                std::to_string(kMaxJsonBytes >> 20) + " MiB of JSON are read)");
  return text;
}

nlohmann::json parse_json(const std::string& text, const std::string& where) {
  if (text.size() > kMaxJsonBytes)
    throw Error(where + ": JSON text of " + std::to_string(text.size()) + " bytes (at most " +
                std::to_string(kMaxJsonBytes >> 20) + " MiB)");
  prescan(text, where);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw Error(where + ": invalid JSON (byte " + std::to_string(e.byte) + ")");
  } catch (const nlohmann::json::exception&) {
    throw Error(where + ": invalid JSON");
  }
}

}  // namespace sparsecast
