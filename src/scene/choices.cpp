#include "scene/choices.hpp"

#include "maps/block_grid.hpp"
#include "util/error.hpp"

namespace sparsecast {

RenderChoices resolve_choices(const Scene& scene, const DeviceTraits& device) {
  RenderChoices c;
  c.settings = scene.settings;
  RenderSettings& s = c.settings;
  s.filter = scene.filter.fixed.value_or(device.linear_filter ? Filter::Linear : Filter::Exact);
  c.streams = scene.reader && scene.sparse && device.sparse;
  s.ess = scene.ess.fixed.value_or(auto_ess_mode(device.cpu, c.streams));
  s.cells = scene.cells;
  c.block = scene.block                     ? *scene.block
            : scene.cells == CellSkipping::On ? 4u
                                              : auto_dense_block_size(scene.info.dims, device.cpu, s.ess != EssMode::None);
  if (scene.cells == CellSkipping::On && s.ess == EssMode::None)
    throw Error("--cells on skips cells inside occupied blocks: it needs --ess block, chebyshev or anisotropic");
  if (scene.cells == CellSkipping::On && c.streams)
    throw Error("--cells on needs a dense volume (--residency dense): sparse residency has no cell map");
  c.allow_cell_skipping = scene.cells == CellSkipping::On || (scene.cells == CellSkipping::Auto && device.cpu);
  return c;
}

}  // namespace sparsecast
