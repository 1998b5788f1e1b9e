// Fuzzes the NIfTI-1/2 reader (plain and gzip, told by the input's magic): the header decode, the
// size and offset checks, the metadata (JSON that must serialise), and the first slices of
// whatever opens, by rows where the reader can and front to back.
#include <cstdint>
#include <vector>

#include "core/error.hpp"
#include "fuzz_common.hpp"
#include "io/slab_source.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz_input_file(data, size, ".nii");
  try {
    sparsecast::RawReadOptions options;
    if (size > 0 && (data[size - 1] & 1)) options.timepoint = data[size - 1] >> 4;  // 4D files too
    auto source = sparsecast::open_nifti_source(path, options);
    const auto& info = source->info();
    (void)source->metadata().dump();
    (void)source->description();
    const size_t slice = size_t(info.dims[0]) * info.dims[1] * sparsecast::voxel_size(info.type);
    if (slice < (16u << 20)) {
      const uint32_t count = std::min<uint32_t>(2, info.dims[2]);
      std::vector<uint8_t> buffer(slice * 2);
      if (source->reads_rows()) source->read_rows(count - 1, 1, info.dims[1] / 2, info.dims[1] - info.dims[1] / 2, buffer.data());
      source->read_slices(0, count, buffer.data());
    }
  } catch (const sparsecast::Error&) {
  }
  return 0;
}
