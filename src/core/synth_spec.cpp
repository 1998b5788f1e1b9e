// The "synth:SHAPE:WxHxD[:TYPE][:seed=N][:occupancy=F]" input spec (core/synth.hpp).
#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "core/synth.hpp"
#include "util/error.hpp"

namespace sparsecast {

bool is_synth_spec(const std::string& path) { return path.rfind("synth:", 0) == 0; }

SynthOptions parse_synth_spec(const std::string& spec) {
  const std::string syntax = "synth:SHAPE:WxHxD[:TYPE][:seed=N][:occupancy=F]";
  const auto bad = [&](const std::string& why) {
    return Error("bad synthetic source '" + spec + "': " + why + " (expected " + syntax + ")");
  };
  if (!is_synth_spec(spec)) throw bad("it does not start with synth:");
  std::vector<std::string> parts;
  for (size_t pos = 0;;) {
    const size_t colon = spec.find(':', pos);
    parts.push_back(spec.substr(pos, colon == std::string::npos ? std::string::npos : colon - pos));
    if (colon == std::string::npos) break;
    pos = colon + 1;
  }
  if (parts.size() < 3) throw bad("it needs a shape and dimensions");
  SynthOptions o;
  try {
    o.shape = parse_synth_shape(parts[1]);
    o.dims = parse_dims(parts[2]);
  } catch (const Error& e) {
    throw bad(e.what());
  }
  bool typed = false, seeded = false, occupied = false;
  for (size_t i = 3; i < parts.size(); ++i) {
    const std::string& p = parts[i];
    const size_t eq = p.find('=');
    if (eq == std::string::npos) {
      if (typed) throw bad("the voxel type is given twice");
      try {
        o.type = parse_voxel_type(p);
      } catch (const Error&) {
        throw bad("'" + p + "' is neither a voxel type (uint8, uint16, int16, float32) nor seed=N or occupancy=F");
      }
      typed = true;
      continue;
    }
    const std::string key = p.substr(0, eq), value = p.substr(eq + 1);
    if (key == "seed" && !seeded) {
      // Digits only, below 2^64 (no sign, no spaces: strtoull would take " -1").
      if (value.empty() || value.size() > 20 || !std::all_of(value.begin(), value.end(), [](char c) { return c >= '0' && c <= '9'; }))
        throw bad("seed must be a non-negative integer, not '" + value + "'");
      errno = 0;
      o.seed = std::strtoull(value.c_str(), nullptr, 10);
      if (errno == ERANGE) throw bad("seed " + value + " is above 2^64 - 1");
      seeded = true;
    } else if (key == "occupancy" && !occupied) {
      char* end = nullptr;
      o.occupancy = std::strtod(value.c_str(), &end);
      if (value.empty() || *end || !(o.occupancy > 0.0 && o.occupancy < 1.0))
        throw bad("occupancy must be a number in (0, 1), not '" + value + "'");
      if (o.shape != SynthShape::Blobs) throw bad("occupancy is for the blobs shape");
      occupied = true;
    } else if (key == "seed" || key == "occupancy") {
      throw bad(key + " is given twice");
    } else {
      throw bad("unknown option '" + key + "' (seed or occupancy)");
    }
  }
  return o;
}

std::string synth_spec(const SynthOptions& o) {
  static const char* kShapes[] = {"shells", "blobs", "noise", "heart"};
  std::string s = std::string("synth:") + kShapes[int(o.shape)] + ":" + format_dims(o.dims) + ":" +
                  std::string(voxel_type_name(o.type));
  if (o.seed != 1) s += ":seed=" + std::to_string(o.seed);
  if (o.shape == SynthShape::Blobs && o.occupancy != 0.05) {
    char text[32];
    // The shortest of %.15g .. %.17g that reads back as the same double.
    for (int digits = 15; digits <= 17; ++digits) {
      std::snprintf(text, sizeof text, "%.*g", digits, o.occupancy);
      if (std::strtod(text, nullptr) == o.occupancy) break;
    }
    s += ":occupancy=" + std::string(text);
  }
  return s;
}

std::string synth_spec_error(const std::string& input) {
  if (!is_synth_spec(input)) return "";
  try {
    parse_synth_spec(input);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace sparsecast
