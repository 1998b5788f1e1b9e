#pragma once

namespace sparsecast {

// Quality settings shared by the GPU renderer and the CPU oracle.
struct RenderSettings {
  unsigned width = 512, height = 512;
  double sampling = 1.0;  // f of Eqn 2
  bool early_ray_termination = true;
  double ert_threshold = 0.99;  // rays stop once accumulated opacity reaches this
};

// Checks ranges and finiteness; throws Error with a one-line reason.
void validate(const RenderSettings& settings);

}  // namespace sparsecast
