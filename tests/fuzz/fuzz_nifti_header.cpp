// Fuzzes the NIfTI-1/2 reader: the header decode, the size and offset checks, the metadata (JSON
// that must serialise), and the first slices of whatever opens, by rows where the reader can and
// front to back. Each input is read as it is and, gzip-compressed, as a .nii.gz: mutated gzip
// bytes rarely inflate to a header at all, so the gzip path gets well-formed streams this way
// (and truncated ones from the input's own gzip seeds).
#include <zlib.h>

#include <cstdint>
#include <vector>

#include "util/error.hpp"
#include "fuzz_common.hpp"
#include "io/slab_source.hpp"

namespace {

void read_some(const std::string& path, const sparsecast::RawReadOptions& options) {
  try {
    auto source = sparsecast::open_nifti_source(path, options);
    const auto& info = source->info();
    (void)source->metadata().dump();
    (void)source->description();
    const size_t slice = size_t(info.dims[0]) * info.dims[1] * sparsecast::voxel_size(info.type);
    if (slice < (16u << 20)) {
      const uint32_t count = std::min<uint32_t>(2, info.dims[2]);
      std::vector<uint8_t> buffer(slice * 2);
      if (source->reads_rows())
        source->read_rows(count - 1, 1, info.dims[1] / 2, info.dims[1] - info.dims[1] / 2, buffer.data());
      source->read_slices(0, count, buffer.data());
    }
  } catch (const sparsecast::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  sparsecast::RawReadOptions options;
  if (size > 0 && (data[size - 1] & 1)) options.timepoint = data[size - 1] >> 4;  // 4D files too
  read_some(fuzz_input_file(data, size, ".nii"), options);
  static const std::string gz_path = "/tmp/sparsecast-fuzz-" + std::to_string(::getpid()) + ".nii.gz";
  if (gzFile gz = gzopen(gz_path.c_str(), "wb1")) {
    if (size) gzwrite(gz, data, unsigned(size));
    gzclose(gz);
    read_some(gz_path, options);
  }
  return 0;
}
