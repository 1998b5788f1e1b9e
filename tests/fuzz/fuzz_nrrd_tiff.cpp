// Fuzzes the NRRD header parser and the TIFF reader (chosen by the input's magic), and reads the
// first slices of whatever opens.
#include <cstdint>
#include <vector>

#include "util/error.hpp"
#include "fuzz_common.hpp"
#include "io/slab_source.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz_input_file(data, size, ".in");
  try {
    auto source = sparsecast::open_slab_source(path, {});
    const auto& info = source->info();
    const size_t slice = size_t(info.dims[0]) * info.dims[1] * sparsecast::voxel_size(info.type);
    if (slice < (16u << 20)) {
      std::vector<uint8_t> buffer(slice * 2);
      source->read_slices(0, std::min<uint32_t>(2, info.dims[2]), buffer.data());
    }
  } catch (const sparsecast::Error&) {
  }
  return 0;
}
