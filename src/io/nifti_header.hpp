#pragma once
// The fixed NIfTI-1 (348 bytes) and NIfTI-2 (540 bytes) headers, decoded field by field in either
// byte order (nifti_header.cpp); nifti_source.cpp checks what the fields say and reads the voxels.
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "io/sample_format.hpp"

namespace sparsecast::nifti {

// The fields we use, from either header version, in host order.
struct Header {
  int version = 1;  // 1 or 2
  bool big_endian = false;
  size_t size = 348;  // sizeof_hdr
  std::array<int64_t, 8> dim{};
  std::array<double, 8> pixdim{};
  int datatype = 0, intent_code = 0, xyzt_units = 0, qform_code = 0, sform_code = 0;
  double vox_offset = 0, scl_slope = 0, scl_inter = 0;  // vox_offset as stored, for messages
  std::optional<uint64_t> vox_bytes;  // vox_offset when it is an integral offset past the header, <= 2^62
  std::array<double, 3> quatern{}, qoffset{};
  std::array<std::array<double, 4>, 3> srow{};
  std::string descrip;
};

// The version by sizeof_hdr (0 when neither 348 nor 540 in either byte order); `big` is the byte
// order that gave it. `p` holds at least 4 bytes.
int version_of(const uint8_t* p, bool& big);
// Decodes the fixed header in `p` (n bytes, n >= 4): the magic must be "n+1" / "n+2" (a two-file
// "ni1" / "ni2" header is refused). Throws an Error naming `where`; checks no field's value.
Header decode(const uint8_t* p, size_t n, const std::string& where);
// The sample type of a NIfTI datatype code; nullopt for RGB, complex, 64-bit integers and others.
std::optional<SampleType> sample_type(int datatype);
// The name of an unsupported datatype code ("RGB24", "complex64", ...).
std::string datatype_name(int datatype);
// "m", "mm" or "um" for xyzt_units, "" when unknown.
const char* space_unit(int units);

}  // namespace sparsecast::nifti
