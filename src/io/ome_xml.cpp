#include "io/ome_xml.hpp"

#include <pugixml.hpp>

#include <cstdlib>
#include <cstring>

#include "util/error.hpp"

namespace sparsecast {
namespace {

// Micrometres per unit for the OME UnitsLength symbols that microscopes use; 0 when unknown.
double micrometres_per(const std::string& unit) {
  if (unit == "µm" || unit == "μm" || unit == "um" || unit == "micron") return 1;
  if (unit == "nm") return 1e-3;
  if (unit == "Å") return 1e-4;
  if (unit == "pm") return 1e-6;
  if (unit == "mm") return 1e3;
  if (unit == "cm") return 1e4;
  if (unit == "m") return 1e6;
  return 0;
}

uint32_t size_attribute(const pugi::xml_node& pixels, const char* name, bool required, const std::string& what) {
  const pugi::xml_attribute a = pixels.attribute(name);
  if (!a) {
    if (required) throw Error(what + ": OME-XML Pixels has no " + name);
    return 1;
  }
  char* end = nullptr;
  const unsigned long long v = std::strtoull(a.value(), &end, 10);
  if (end == a.value() || *end != '\0' || a.value()[0] == '-' || v == 0 || v > UINT32_MAX)
    throw Error(what + ": OME-XML Pixels " + name + "=\"" + a.value() + "\" is not a positive 32-bit size");
  return uint32_t(v);
}

// PhysicalSize{X,Y,Z} and its unit (OME's default is µm); a missing size is 1 in that unit.
double physical_size(const pugi::xml_node& pixels, char axis, std::string* unit, const std::string& what) {
  const std::string name = std::string("PhysicalSize") + axis;
  const pugi::xml_attribute u = pixels.attribute((name + "Unit").c_str());
  *unit = u ? u.value() : "µm";
  const pugi::xml_attribute a = pixels.attribute(name.c_str());
  if (!a) return 1;
  char* end = nullptr;
  const double v = std::strtod(a.value(), &end);
  if (end == a.value() || *end != '\0' || !(v > 0) || v > 1e30)
    throw Error(what + ": OME-XML Pixels " + name + "=\"" + a.value() + "\" is not a positive size");
  return v;
}

}  // namespace

uint64_t OmePixels::page(uint32_t z, uint32_t c, uint32_t t) const {
  uint64_t index = 0, stride = 1;
  for (size_t i = 2; i < dimension_order.size(); ++i) {
    const char d = dimension_order[i];
    const uint64_t at = d == 'Z' ? z : d == 'C' ? c : t;
    const uint64_t size = d == 'Z' ? size_z : d == 'C' ? size_c : size_time;
    index += at * stride;
    stride *= size;
  }
  return index;
}

std::optional<OmePixels> parse_ome_xml(const std::string& description, const std::string& what) {
  // Cheap test first: ImageJ writes "ImageJ=1.54f\nimages=..." and many tools free text.
  if (description.find("<OME") == std::string::npos) return std::nullopt;
  pugi::xml_document doc;
  const pugi::xml_parse_result parsed = doc.load_buffer(description.data(), description.size());
  if (!parsed)
    throw Error(what + ": its OME-XML does not parse (" + parsed.description() + " at byte " +
                std::to_string(parsed.offset) + ")");
  // Namespaced documents (ome:OME) are rare in TIFFs; the element names are matched without prefix.
  const auto local = [](const pugi::xml_node& n, const char* name) {
    for (const pugi::xml_node c : n.children()) {
      const char* full = c.name();
      const char* colon = std::strrchr(full, ':');
      if (std::strcmp(colon ? colon + 1 : full, name) == 0) return c;
    }
    return pugi::xml_node();
  };
  const pugi::xml_node pixels = local(local(local(doc, "OME"), "Image"), "Pixels");
  if (!pixels) throw Error(what + ": its OME-XML has no OME/Image/Pixels element");
  OmePixels p;
  p.size_x = size_attribute(pixels, "SizeX", true, what);
  p.size_y = size_attribute(pixels, "SizeY", true, what);
  p.size_z = size_attribute(pixels, "SizeZ", false, what);
  p.size_c = size_attribute(pixels, "SizeC", false, what);
  p.size_time = size_attribute(pixels, "SizeT", false, what);
  if (const pugi::xml_attribute order = pixels.attribute("DimensionOrder")) p.dimension_order = order.value();
  const std::string& o = p.dimension_order;
  const bool valid = o.size() == 5 && o.compare(0, 2, "XY") == 0 && o.find('Z') != std::string::npos &&
                     o.find('C') != std::string::npos && o.find('T') != std::string::npos;
  if (!valid) throw Error(what + ": OME-XML DimensionOrder \"" + o + "\" is not XY followed by Z, C and T");
  for (const pugi::xml_node c : pixels.children()) {
    const char* full = c.name();
    const char* colon = std::strrchr(full, ':');
    if (std::strcmp(colon ? colon + 1 : full, "Channel") != 0 || p.channels.size() >= p.size_c) continue;
    ChannelDisplay d;
    d.name = c.attribute("Name").value();
    // Color: RGBA packed in a signed 32-bit integer, red in the top byte (-1 is opaque white). One
    // that does not parse as such is left out (the voxels are right without it).
    const char* color = c.attribute("Color").value();
    char* end = nullptr;
    const long long v = *color ? std::strtoll(color, &end, 10) : 0;
    if (*color && end && *end == '\0' && v >= INT32_MIN && v <= INT32_MAX) {
      const uint32_t rgba = uint32_t(int32_t(v));
      d.color = Vec3{double(rgba >> 24) / 255, double((rgba >> 16) & 255) / 255, double((rgba >> 8) & 255) / 255};
    }
    p.channels.push_back(std::move(d));
  }
  std::string units[3];
  for (int i = 0; i < 3; ++i) p.spacing[i] = physical_size(pixels, "XYZ"[i], &units[i], what);
  p.unit = units[0];
  if (units[1] != units[0] || units[2] != units[0]) {
    // Mixed units (nm in x/y, µm in z is common): everything in micrometres.
    for (int i = 0; i < 3; ++i) {
      const double f = micrometres_per(units[i]);
      if (f == 0) throw Error(what + ": OME-XML length unit \"" + units[i] + "\" is not one sparsecast converts");
      p.spacing[i] *= f;
    }
    p.unit = "µm";
  }
  return p;
}

}  // namespace sparsecast
