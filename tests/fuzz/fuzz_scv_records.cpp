// Structure-aware fuzzing of the .scv reader (issue 16): random flips are all caught by the CRCs,
// so this target starts from a real brick file (converted once at start-up), applies edits that
// the input describes to its header, directory, brick and summary indexes and payloads, and
// re-encodes the records with valid CRCs (scv_patch.hpp, the project's own encoders), so that
// every input reaches the semantic checks behind the checksums.
#include <cstdint>
#include <cstring>
#include <fstream>
#include <optional>

#include "convert/brick_converter.hpp"
#include "core/checked.hpp"
#include "util/error.hpp"
#include "core/synth.hpp"
#include "fuzz_common.hpp"
#include "io/scv_reader.hpp"
#include "io/slab_source.hpp"
#include "scv_patch.hpp"

using namespace sparsecast;

namespace {

std::vector<uint8_t> seed_file() {
  SynthOptions o;
  o.shape = SynthShape::Blobs;
  o.dims = {70, 40, 36};
  o.type = VoxelType::UInt16;
  o.occupancy = 0.3;
  const std::string raw = "/tmp/sparsecast-fuzz-seed-" + std::to_string(::getpid()) + "_70x40x36_uint16.raw";
  const std::string scv = raw + ".scv";
  synth_to_raw(o, raw, {});
  auto source = open_raw_source(raw, {});
  convert_to_scv(*source, scv, {});
  std::ifstream in(scv, std::ios::binary);
  std::vector<uint8_t> bytes{std::istreambuf_iterator<char>(in), {}};
  std::remove(raw.c_str());
  std::remove(scv.c_str());
  return bytes;
}

struct Input {
  const uint8_t* p;
  size_t n;
  bool empty() const { return n == 0; }
  template <typename T>
  T take() {
    T v{};
    const size_t k = std::min(sizeof(T), n);
    std::memcpy(&v, p, k);
    p += k;
    n -= k;
    return v;
  }
};

// Values that make interesting sizes: small, near powers of two, near 2^32 and 2^64.
uint64_t interesting(Input& in) {
  const uint8_t kind = in.take<uint8_t>();
  const uint64_t raw = in.take<uint64_t>();
  switch (kind % 6) {
    case 0: return raw % 64;
    case 1: return (uint64_t(1) << (raw % 64)) + int8_t(raw >> 8);
    case 2: return 0xffffffffull - raw % 256;
    case 3: return ~uint64_t(0) - raw % 256;
    case 4: return raw % 100000;
    default: return raw;
  }
}

// Brick v (mod the level's count) of level l, if its index entry lies within the file, whatever
// the edited brick counts say (i < file size keeps (i + 1) * 32 from wrapping).
std::optional<size_t> brick_entry_in_file(const test_support::ScvPatch& f, uint32_t l, uint64_t v) {
  const scv::Level& lv = f.directory.levels[l];
  const size_t count = size_t(lv.bricks[0]) * lv.bricks[1] * lv.bricks[2];
  if (!count) return std::nullopt;
  const size_t i = v % count;
  if (i >= f.bytes.size() || !checked::within(lv.brick_index_offset, (i + 1) * scv::kBrickEntryBytes, f.bytes.size()))
    return std::nullopt;
  return i;
}

void edit(test_support::ScvPatch& f, Input& in) {
  const uint8_t op = in.take<uint8_t>();
  const uint32_t L = uint32_t(f.directory.levels.size());
  const uint32_t l = L ? in.take<uint8_t>() % L : 0;
  const uint64_t v = interesting(in);
  const double d = in.take<double>();
  switch (op % 12) {
    case 0: f.header.dims[v % 3] = uint32_t(interesting(in)); break;
    case 1: f.header.level_count = uint32_t(v % 40); break;
    case 2: f.header.type = VoxelType(v % 6); break;
    case 3: f.header.spacing[v % 3] = d; break;
    case 4: (v & 1 ? f.header.value_max : f.header.value_min) = d; break;
    case 5: f.header.directory_offset = v; break;
    case 6: {
      scv::Level& lv = f.directory.levels[l];
      const uint64_t w = interesting(in);
      switch (v % 7) {
        case 0: lv.dims[w % 3] = uint32_t(w); break;
        case 1: lv.bricks[w % 3] = uint32_t(w); break;
        case 2: lv.blocks[w % 3] = uint32_t(w); break;
        case 3: lv.brick_index_offset = w; break;
        case 4: lv.summary_index_offset = w; break;
        default: lv.raw_bytes = w; break;
      }
      break;
    }
    case 7: (v & 1 ? f.directory.metadata_bytes : f.directory.metadata_offset) = interesting(in); break;
    case 8: {  // a brick entry field
      const std::optional<size_t> brick = brick_entry_in_file(f, l, v);
      if (!brick) break;
      const size_t i = *brick;
      scv::BrickEntry e = f.brick(l, i);
      const uint64_t w = interesting(in);
      switch (w % 5) {
        case 0: e.offset = interesting(in); break;
        case 1: e.bytes = uint32_t(interesting(in)); break;
        case 2: e.min = d; break;
        case 3: e.max = d; break;
        default: e.bytes = 0; e.min = d; break;
      }
      f.set_brick(l, i, e);
      break;
    }
    case 9: {  // corrupt a payload and give it a matching CRC: zstd sees the corrupt frame
      const std::optional<size_t> brick = brick_entry_in_file(f, l, v);
      if (!brick) break;
      const size_t i = *brick;
      scv::BrickEntry e = f.brick(l, i);
      if (e.bytes == 0 || !checked::within(e.offset, e.bytes, f.bytes.size())) break;
      f.bytes[e.offset + interesting(in) % e.bytes] ^= uint8_t(1 + v % 255);
      e.crc = scv::crc32(&f.bytes[e.offset], e.bytes);
      f.set_brick(l, i, e);
      break;
    }
    case 10: {  // a summary entry field
      const scv::Level& lv = f.directory.levels[l];
      const size_t i = lv.blocks[2] ? v % lv.blocks[2] : 0;
      if (!lv.blocks[2] || !checked::within(lv.summary_index_offset, (i + 1) * scv::kSummaryEntryBytes, f.bytes.size()))
        break;
      scv::SummaryEntry e = f.summary(l, i);
      const uint64_t w = interesting(in);
      if (w % 2) e.offset = interesting(in);
      else e.bytes = uint32_t(interesting(in));
      f.set_summary(l, i, e);
      break;
    }
    default:  // drop or add a level record
      if (v % 2 && L > 1) f.directory.levels.pop_back();
      else if (L) f.directory.levels.push_back(f.directory.levels.back());
      break;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::vector<uint8_t> seed = seed_file();
  test_support::ScvPatch f = test_support::ScvPatch::from_bytes(seed);
  Input in{data, size};
  for (int k = 0; k < 8 && !in.empty(); ++k) edit(f, in);
  // The directory is written where the (possibly edited) header says, if that is inside a sane
  // bound; the header is re-encoded with its CRC either way.
  if (f.header.directory_offset <= f.bytes.size() + 4096 && f.directory.levels.size() < 64) {
    f.write_header_and_directory();
  } else {
    f.write_header();
  }
  const std::string path = fuzz_input_file(f.bytes.data(), f.bytes.size(), ".scv");
  try {
    const ScvReader reader(path);
    for (uint32_t l = 0; l < reader.levels().size(); ++l) {
      const auto& lv = reader.levels()[l];
      if (uint64_t(lv.dims[0]) * lv.dims[1] * lv.dims[2] < (16u << 20)) reader.read_level(l);
      reader.read_block_summaries(l);
    }
  } catch (const Error&) {
  }
  return 0;
}
