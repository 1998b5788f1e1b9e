// Fuzzes the .scv reader: header, directory, indexes, bricks and block summaries.
#include <cstdint>

#include "util/error.hpp"
#include "fuzz_common.hpp"
#include "io/scv_reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz_input_file(data, size, ".scv");
  try {
    const sparsecast::ScvReader reader(path);
    for (uint32_t l = 0; l < reader.levels().size(); ++l) {
      const auto& lv = reader.levels()[l];
      // The reader bounds every index by the file size, so a level of a small input is small.
      if (uint64_t(lv.dims[0]) * lv.dims[1] * lv.dims[2] < (16u << 20)) reader.read_level(l);
      reader.read_block_summaries(l);
    }
  } catch (const sparsecast::Error&) {
  }
  return 0;
}
