#pragma once
// The choices a scene leaves to the device ("auto"): filter, skipping mode, block size and cell
// skipping, made by one function for every command, the viewer and the sweep.
#include "core/render_settings.hpp"
#include "scene/scene.hpp"

namespace sparsecast {

// What the device offers that the choices depend on.
struct DeviceTraits {
  bool cpu = false;            // lavapipe: a CPU device
  bool sparse = false;         // sparse 3D residency
  bool linear_filter = false;  // filters the volume's format linearly
  bool neighbour_texels = false;  // can hold the volume's neighbour texels (NeighbourTexels::possible)
};

struct RenderChoices {
  RenderSettings settings;  // the scene's, with ess and filter resolved; cells as asked (see below)
  unsigned block = 4;       // the dense volume's block size (a streamed file's comes from plan_stream)
  bool streams = false;     // a brick file drawn from sparse residency through the streaming engine
  // Whether the renderer may keep a copy of the voxels for cell skipping. settings.cells stays as
  // asked; the renderer clamps it to Off where it builds no cell map (cell_skipping_available).
  bool allow_cell_skipping = false;
  // Whether the renderer keeps the dense volume's neighbour texels (RendererOptions): on a CPU
  // device, for one channel in memory (not streamed) drawn with the exact filter.
  bool neighbour_texels = false;
};

// Resolves every "auto" of `scene` for `device`; writes nothing into the scene. Throws Error for
// combinations the device cannot draw (--cells on without skipping, or on a streamed file).
//   filter: linear where the device filters the format (sweep's filter rows: within 1/255 of the
//           oracle on the sweep volumes, and faster), exact otherwise;
//   ess:    auto_ess_mode (anisotropic for a volume in memory on a CPU device, else Chebyshev);
//   block:  given, else 4 for --cells on (cell masks are made for 4^3 blocks), else
//           auto_dense_block_size;
//   cells:  allowed for on, and for auto on a CPU device (lavapipe, where it is measured to pay).
RenderChoices resolve_choices(const Scene& scene, const DeviceTraits& device);

}  // namespace sparsecast
