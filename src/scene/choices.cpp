#include "scene/choices.hpp"

#include "maps/block_grid.hpp"
#include "util/error.hpp"

namespace sparsecast {

RenderChoices resolve_choices(const Scene& scene, const DeviceTraits& device) {
  RenderChoices c;
  c.settings = scene.settings;
  RenderSettings& s = c.settings;
  // Several channels are sampled exactly: the device's filter would blend a channel's first and
  // last slices with its neighbours' in the stacked image (raycast_channels.glsl).
  const bool channels = scene.channels.size() > 1;
  if (channels && scene.filter.fixed == Filter::Linear)
    throw Error("--filter linear draws one channel (several are sampled with --filter exact)");
  s.filter = scene.filter.fixed.value_or(device.linear_filter && !channels ? Filter::Linear : Filter::Exact);
  c.streams = scene.reader && scene.sparse && device.sparse;
  // The auto filter stays linear where the device filters, though exact from the neighbour
  // texels is faster on dense, visible volumes (docs/benchmarks.md): the brick file of the same
  // volume streams from sparse images, which hold no neighbour texels, and must draw the same
  // picture (issue 26: one picture per volume).
  c.neighbour_texels = device.cpu && device.neighbour_texels && !channels && !c.streams && s.filter == Filter::Exact;
  s.ess = scene.ess.fixed.value_or(auto_ess_mode(device.cpu, c.streams));
  s.cells = scene.cells;
  c.block = scene.block                     ? *scene.block
            : scene.cells == CellSkipping::On ? 4u
                                              : auto_dense_block_size(scene.info.dims, device.cpu, s.ess != EssMode::None);
  if (scene.cells == CellSkipping::On && s.ess == EssMode::None)
    throw Error("--cells on skips cells inside occupied blocks: it needs --ess block, chebyshev or anisotropic");
  if (scene.cells == CellSkipping::On && channels)
    throw Error("--cells on draws one channel (several channels skip by blocks only)");
  if (scene.cells == CellSkipping::On && c.streams)
    throw Error("--cells on needs a dense volume (--residency dense): sparse residency has no cell map");
  c.allow_cell_skipping = scene.cells == CellSkipping::On || (scene.cells == CellSkipping::Auto && device.cpu);
  return c;
}

}  // namespace sparsecast
