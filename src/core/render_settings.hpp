#pragma once

#include <string>

#include "core/effects.hpp"

namespace sparsecast {

// Empty-space skipping: none, block (Eqns 6-8, one block per occupancy-map sample) or
// Chebyshev (Eqns 9-11, many blocks per distance-map sample).
enum class EssMode { None, Block, Chebyshev };
EssMode parse_ess_mode(const std::string& text);  // "none", "block", "chebyshev"; throws Error
const char* ess_mode_name(EssMode mode);

// Quality settings shared by the GPU renderer and the CPU oracle.
struct RenderSettings {
  unsigned width = 512, height = 512;
  double sampling = 1.0;  // f of Eqn 2
  bool early_ray_termination = true;
  double ert_threshold = 0.99;  // rays stop once accumulated opacity reaches this
  EssMode ess = EssMode::None;
  Effects effects;  // none by default
};

// Checks ranges and finiteness (effects included); throws Error with a one-line reason.
void validate(const RenderSettings& settings);

}  // namespace sparsecast
