#include "scene/option_syntax.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "util/error.hpp"

namespace sparsecast {
namespace {

bool parse_double(const std::string& text, double& out) {
  if (text.empty()) return false;
  char* end = nullptr;
  out = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && std::isfinite(out);
}

}  // namespace

Vec3 parse_vec3(const std::string& text, const char* option) {
  Vec3 v;
  size_t start = 0;
  for (int i = 0; i < 3; ++i) {
    const size_t comma = text.find(',', start);
    const bool last = i == 2;
    if (last != (comma == std::string::npos) || !parse_double(text.substr(start, comma - start), v[i]))
      throw Error(std::string(option) + " needs three finite numbers X,Y,Z, got '" + text + "'");
    start = comma + 1;
  }
  return v;
}

ClipBox parse_clip_box(const std::string& text, const char* option) {
  ClipBox box{};
  size_t start = 0;
  for (int a = 0; a < 3; ++a) {
    const size_t comma = text.find(',', start);
    const bool last = a == 2;
    const std::string part = text.substr(start, last || comma == std::string::npos ? std::string::npos : comma - start);
    const size_t colon = part.find(':');
    if (last != (comma == std::string::npos) || colon == std::string::npos ||
        !parse_double(part.substr(0, colon), box[a][0]) || !parse_double(part.substr(colon + 1), box[a][1]))
      throw Error(std::string(option) + " needs X0:X1,Y0:Y1,Z0:Z1 (finite world coordinates), got '" + text + "'");
    start = comma + 1;
  }
  Clip clip;
  clip.box = box;
  validate(clip, option);  // lo < hi per axis
  return box;
}

std::pair<unsigned, unsigned> parse_image_size(const std::string& text, const char* option) {
  const size_t x = text.find_first_of("xX");
  const auto bad = [&] { return Error(std::string(option) + " needs WxH with 1 <= W, H <= 16384, got '" + text + "'"); };
  if (x == std::string::npos) throw bad();
  double w, h;
  if (!parse_double(text.substr(0, x), w) || !parse_double(text.substr(x + 1), h)) throw bad();
  if (w != std::floor(w) || h != std::floor(h) || w < 1 || h < 1 || w > 16384 || h > 16384) throw bad();
  return {unsigned(w), unsigned(h)};
}

std::pair<double, double> parse_range(const std::string& text, const char* option) {
  double lo = 0, hi = 0;
  const size_t colon = text.find(':');
  if (colon == std::string::npos || !parse_double(text.substr(0, colon), lo) ||
      !parse_double(text.substr(colon + 1), hi) || !(lo < hi))
    throw Error(std::string(option) + " needs LO:HI with finite LO < HI, got '" + text + "'");
  // The table's scale is 1 / (HI - LO): a span that overflows (-1e308:1e308) would map every
  // value to entry 0.
  if (!std::isfinite(hi - lo))
    throw Error(std::string(option) + " LO:HI spans more than the largest double, got '" + text + "'");
  return {lo, hi};
}

uint64_t parse_byte_size(const std::string& text, const char* option) {
  const std::string name(option);
  size_t used = 0;
  double value = 0;
  try {
    value = std::stod(text, &used);
  } catch (...) {
    throw Error(name + " must be a size like 512M or 2G (got '" + text + "')");
  }
  std::string unit = text.substr(used);
  for (char& c : unit) c = char(std::toupper(static_cast<unsigned char>(c)));
  double scale = 1;
  if (unit == "" || unit == "B") scale = 1;
  else if (unit == "K" || unit == "KB" || unit == "KIB") scale = 1024.0;
  else if (unit == "M" || unit == "MB" || unit == "MIB") scale = 1024.0 * 1024;
  else if (unit == "G" || unit == "GB" || unit == "GIB") scale = 1024.0 * 1024 * 1024;
  else if (unit == "T" || unit == "TB" || unit == "TIB") scale = 1024.0 * 1024 * 1024 * 1024;
  else throw Error(name + " has an unknown unit '" + text.substr(used) + "' (use K, M, G or T)");
  if (!(value > 0) || !std::isfinite(value) || value * scale > 1e18)
    throw Error(name + " must be a positive size (got '" + text + "')");
  // Fractions mean what they say (0.5G is 512 MiB, rounded down to a byte); a size under one
  // byte would round to 0: refused.
  if (value * scale < 1) throw Error(name + " must be at least one byte (got '" + text + "')");
  return uint64_t(value * scale);
}

bool parse_on_off(const std::string& text, const char* option) {
  if (text == "on") return true;
  if (text == "off") return false;
  throw Error(std::string(option) + " must be on or off (got '" + text + "')");
}

CellSkipping parse_cells(const std::string& text, const char* option) {
  if (text == "auto") return CellSkipping::Auto;
  if (text == "on") return CellSkipping::On;
  if (text == "off") return CellSkipping::Off;
  throw Error(std::string(option) + " must be auto, on or off (got '" + text + "')");
}

const char* cells_name(CellSkipping cells) {
  switch (cells) {
    case CellSkipping::On: return "on";
    case CellSkipping::Off: return "off";
    default: return "auto";
  }
}

std::string parse_axis_view(const std::string& text, const char* option) {
  if (text.size() == 2 && (text[0] == '+' || text[0] == '-') && (text[1] == 'x' || text[1] == 'y' || text[1] == 'z'))
    return text;
  throw Error(std::string(option) + " must be one of +x -x +y -y +z -z (got '" + text + "')");
}

ResidencyMode parse_residency(const std::string& text, const char* option) {
  if (text == "auto") return ResidencyMode::Auto;
  if (text == "sparse") return ResidencyMode::Sparse;
  if (text == "dense") return ResidencyMode::Dense;
  throw Error(std::string(option) + " must be auto, sparse or dense (got '" + text + "')");
}

const char* residency_name(ResidencyMode mode) {
  switch (mode) {
    case ResidencyMode::Sparse: return "sparse";
    case ResidencyMode::Dense: return "dense";
    default: return "auto";
  }
}

JitterChoice parse_jitter(const std::string& text, const char* option) {
  if (text == "on" || text == "off") return {text == "on", false, 1};
  size_t used = 0;
  unsigned long seed = 0;
  try {
    seed = std::stoul(text, &used);
  } catch (...) {
    used = 0;
  }
  if (used == 0 || used != text.size() || seed > 0xffffffffu || text[0] == '-' || text[0] == '+')
    throw Error(std::string(option) + " must be on, off or a seed in [0, 2^32)");
  return {true, true, uint32_t(seed)};
}

std::vector<std::array<double, 2>> parse_gradient_points(const std::string& text, const char* option) {
  std::vector<std::array<double, 2>> points;
  if (text == "off") return points;
  std::stringstream list(text);
  std::string item;
  while (std::getline(list, item, ',')) {
    double m = 0, f = 0;
    char colon = 0, extra = 0;
    if (std::sscanf(item.c_str(), "%lf %c %lf %c", &m, &colon, &f, &extra) != 3 || colon != ':')
      throw Error(std::string(option) + " must be M:F,M:F,... or off (got '" + item + "')");
    points.push_back({m, f});
  }
  if (points.empty()) throw Error(std::string(option) + " must be M:F,M:F,... or off (got '" + text + "')");
  return points;
}

OverlaySet parse_overlays(const std::string& text, const char* option) {
  OverlaySet set;
  if (text == "none") return set;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    const std::string item = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (item == "scale-bar" || item == "scale_bar") set.scale_bar = true;
    else if (item == "axes") set.axes = true;
    else if (item == "colorbar" || item == "colourbar") set.colorbar = true;
    else
      throw Error(std::string(option) + " takes scale-bar, axes, colorbar (comma-separated) or none, not '" + item + "'");
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return set;
}

}  // namespace sparsecast
