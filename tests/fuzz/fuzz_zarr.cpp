// Fuzzes the Zarr reader: the input is split into an array's metadata text (.zarray or zarr.json)
// and one or two chunk (or shard) files in a temporary directory, which is then opened and read.
//   byte 0: bit 0 set: zarr.json (v3), else .zarray (v2); bit 1 set: 2D chunk names ("0.0",
//           "c/0/0"), else 3D ("0.0.0", "c/0/0/0"); bit 2 set: "/" separators for v2 ("0/0/0")
//   bytes 1-2, 3-4: the metadata's and the first file's lengths (little-endian); the rest is the
//   second file (chunk 1 along the last axis). An empty piece is a missing file.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <vector>

#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "fuzz_common.hpp"

namespace fs = std::filesystem;

namespace {

// An empty piece is no file: a missing chunk, read as the fill value.
void put(const fs::path& p, const uint8_t* data, size_t size) {
  if (size == 0) return;
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(data), std::streamsize(size));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const fs::path dir = fs::temp_directory_path() / ("sparsecast-fuzz-zarr-" + std::to_string(::getpid()));
  if (size < 5) return 0;
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir);
  const uint8_t mode = data[0];
  size_t meta = size_t(data[1]) | size_t(data[2]) << 8, first = size_t(data[3]) | size_t(data[4]) << 8;
  data += 5;
  size -= 5;
  meta = std::min(meta, size);
  first = std::min(first, size - meta);
  const bool v3 = mode & 1, two_d = mode & 2;
  const std::string sep = (mode & 4) ? "/" : ".";
  put(dir / (v3 ? "zarr.json" : ".zarray"), data, meta);
  const std::string prefix = v3 ? "c/" : "", s = v3 ? "/" : sep;
  const std::string stem = prefix + (two_d ? "0" : "0" + s + "0") + s;
  put(dir / (stem + "0"), data + meta, first);
  put(dir / (stem + "1"), data + meta + first, size - meta - first);
  try {
    auto source = sparsecast::open_slab_source(dir.string(), {});
    fuzz_read_bounded_slices(*source, true);
  } catch (const sparsecast::Error&) {
  }
  return 0;
}
