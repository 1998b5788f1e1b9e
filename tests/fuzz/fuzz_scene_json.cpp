// Fuzzes the JSON a user hands the program (issue 16): scene files through the real scene parser
// (read_scene_file, which also checks the inline transfer function and effects), transfer
// functions and 2D transfer functions through theirs. Every input must end in success or an
// Error; anything else (a crash, a sanitizer report, another exception type) is a finding.
#include <cstdint>
#include <string>

#include "scene/scene_desc.hpp"
#include "util/error.hpp"
#include "util/json_input.hpp"
#include "core/transfer_function.hpp"
#include "fuzz_common.hpp"

using namespace sparsecast;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    TransferFunction::from_json_text(text, "fuzz");
  } catch (const Error&) {
  }
  try {
    Effects effects;
    parse_transfer_2d_json(parse_json(text, "fuzz"), "fuzz", effects);
  } catch (const Error&) {
  }
  try {
    read_scene_file(fuzz_input_file(data, size, ".json"));
  } catch (const Error&) {
  }
  return 0;
}
