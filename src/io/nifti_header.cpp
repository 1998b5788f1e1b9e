// NIfTI-1/2 header decode: fixed offsets (the NIfTI-1 and NIfTI-2 C structs, as nibabel's
// header_dtype lists them), both byte orders. Nothing here trusts a value: n is checked against
// the header size before any field is loaded, and nifti_source.cpp checks each value it uses.
#include "io/nifti_header.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>

#include "core/checked.hpp"
#include "util/error.hpp"

namespace sparsecast::nifti {
namespace {

constexpr char kMagic2[8] = {'n', '+', '2', '\0', '\r', '\n', '\032', '\n'};

// Fixed-offset loads from the header bytes in the file's byte order.
struct Fields {
  const uint8_t* p;
  bool big;
  template <class T>
  T get(size_t offset) const {
    uint8_t b[sizeof(T)];
    std::memcpy(b, p + offset, sizeof b);
    if (big) std::reverse(b, b + sizeof b);
    T v;
    std::memcpy(&v, b, sizeof v);
    return v;
  }
};

// A NIfTI-1 float as the shortest decimal that reads back as the same float (0.88f is kept as
// 0.88, not 0.87999999523), which is what the program that wrote the file had.
double decimal(float f) {
  if (!std::isfinite(f)) return f;
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, f);
  double d = f;
  std::from_chars(buf, r.ptr, d);
  return d;
}

// Header text for JSON and messages: printable ASCII only (nlohmann refuses invalid UTF-8).
std::string printable(const char* s, size_t n) {
  std::string out;
  for (size_t i = 0; i < n && s[i]; ++i) out += (s[i] >= 0x20 && s[i] < 0x7f) ? s[i] : '?';
  return out;
}

}  // namespace

// The version by sizeof_hdr (0 when neither 348 nor 540 in either byte order).
int version_of(const uint8_t* p, bool& big) {
  for (bool b : {false, true}) {
    const int32_t n = Fields{p, b}.get<int32_t>(0);
    big = b;
    if (n == 348) return 1;
    if (n == 540) return 2;
  }
  return 0;
}

// Decodes the fixed header in `p` (n bytes, n >= 4). Throws naming `where`.
Header decode(const uint8_t* p, size_t n, const std::string& where) {
  Header h;
  h.version = version_of(p, h.big_endian);
  if (h.version == 0)
    throw Error(where + " is not a NIfTI file (sizeof_hdr is " + std::to_string(Fields{p, false}.get<int32_t>(0)) +
                ", not 348 or 540)");
  h.size = h.version == 1 ? 348 : 540;
  if (n < h.size)
    throw Error(where + ": truncated NIfTI-" + std::to_string(h.version) + " header (" + std::to_string(n) + " of " +
                std::to_string(h.size) + " bytes)");
  const Fields f{p, h.big_endian};
  const char* magic = reinterpret_cast<const char*>(p + (h.version == 1 ? 344 : 4));
  const bool pair = magic[0] == 'n' && magic[1] == 'i' && magic[2] == char('0' + h.version) && magic[3] == 0;
  if (pair)
    throw Error(where + " is the header of a two-file NIfTI (.hdr/.img, magic 'ni" + std::to_string(h.version) +
                "'); only single-file .nii and .nii.gz are supported");
  if (h.version == 1 ? std::memcmp(magic, "n+1", 4) != 0 : std::memcmp(magic, kMagic2, 8) != 0)
    throw Error(where + ": bad NIfTI-" + std::to_string(h.version) + " magic '" + printable(magic, 4) + "' (n+" +
                std::to_string(h.version) + " expected)");
  if (h.version == 1) {
    for (int i = 0; i < 8; ++i) h.dim[i] = f.get<int16_t>(40 + 2 * i);
    for (int i = 0; i < 8; ++i) h.pixdim[i] = decimal(f.get<float>(76 + 4 * i));
    h.intent_code = f.get<int16_t>(68);
    h.datatype = f.get<int16_t>(70);
    const float vo = f.get<float>(108);
    h.vox_offset = vo;
    if (std::isfinite(vo) && vo >= float(h.size) && vo <= float(checked::kMaxBytes) && vo == std::floor(vo))
      h.vox_bytes = uint64_t(vo);
    h.scl_slope = decimal(f.get<float>(112));
    h.scl_inter = decimal(f.get<float>(116));
    h.xyzt_units = p[123];
    h.descrip = printable(reinterpret_cast<const char*>(p + 148), 80);
    h.qform_code = f.get<int16_t>(252);
    h.sform_code = f.get<int16_t>(254);
    for (int i = 0; i < 3; ++i) h.quatern[i] = decimal(f.get<float>(256 + 4 * i));
    for (int i = 0; i < 3; ++i) h.qoffset[i] = decimal(f.get<float>(268 + 4 * i));
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) h.srow[r][c] = decimal(f.get<float>(280 + 16 * r + 4 * c));
  } else {
    h.datatype = f.get<int16_t>(12);
    for (int i = 0; i < 8; ++i) h.dim[i] = f.get<int64_t>(16 + 8 * i);
    for (int i = 0; i < 8; ++i) h.pixdim[i] = f.get<double>(104 + 8 * i);
    const int64_t vo = f.get<int64_t>(168);
    h.vox_offset = double(vo);
    if (vo >= int64_t(h.size) && vo <= int64_t(checked::kMaxBytes)) h.vox_bytes = uint64_t(vo);
    h.scl_slope = f.get<double>(176);
    h.scl_inter = f.get<double>(184);
    h.descrip = printable(reinterpret_cast<const char*>(p + 240), 80);
    h.qform_code = f.get<int32_t>(344);
    h.sform_code = f.get<int32_t>(348);
    for (int i = 0; i < 3; ++i) h.quatern[i] = f.get<double>(352 + 8 * i);
    for (int i = 0; i < 3; ++i) h.qoffset[i] = f.get<double>(376 + 8 * i);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) h.srow[r][c] = f.get<double>(400 + 32 * r + 8 * c);
    h.xyzt_units = f.get<int32_t>(500);
    h.intent_code = f.get<int32_t>(504);
  }
  return h;
}

std::optional<SampleType> sample_type(int datatype) {
  switch (datatype) {
    case 2: return SampleType::U8;
    case 4: return SampleType::I16;
    case 8: return SampleType::I32;
    case 16: return SampleType::F32;
    case 64: return SampleType::F64;
    case 256: return SampleType::I8;
    case 512: return SampleType::U16;
    case 768: return SampleType::U32;
    default: return std::nullopt;
  }
}

std::string datatype_name(int datatype) {
  switch (datatype) {
    case 0: return "unknown";
    case 1: return "binary";
    case 32: return "complex64";
    case 128: return "RGB24";
    case 1024: return "int64";
    case 1280: return "uint64";
    case 1536: return "float128";
    case 1792: return "complex128";
    case 2048: return "complex256";
    case 2304: return "RGBA32";
    default: return "unknown";
  }
}

const char* space_unit(int units) {
  switch (units & 7) {
    case 1: return "m";
    case 2: return "mm";
    case 3: return "um";
    default: return "";
  }
}

}  // namespace sparsecast::nifti
