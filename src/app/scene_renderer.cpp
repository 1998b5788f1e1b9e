#include "app/render_setup.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <limits>

#include "app/cli_common.hpp"
#include "core/block_grid.hpp"
#include "core/error.hpp"
#include "shared_types.h"
#include "stream/stream_plan.hpp"
#include "stream/volume_stream.hpp"

// SceneRenderer: the device, the renderer and (for brick files) the streaming engine for one
// Scene, with the choices made per device (filter, skipping mode, block size, cell skipping).
namespace sparsecast::app {

namespace {
gpu::ContextOptions context_options_for(const Scene& scene, gpu::ContextOptions options) {
  options.device = scene.device;
  return options;
}
}  // namespace


namespace {

// The largest device-local heap: lavapipe reports host memory here.
uint64_t device_heap_bytes(const gpu::Context& context) {
  VkPhysicalDeviceMemoryProperties props;
  vkGetPhysicalDeviceMemoryProperties(context.physical_device(), &props);
  uint64_t best = 0;
  for (uint32_t i = 0; i < props.memoryHeapCount; ++i)
    if (props.memoryHeaps[i].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT) best = std::max<uint64_t>(best, props.memoryHeaps[i].size);
  return best;
}


}  // namespace

SceneRenderer::SceneRenderer(Scene& scene, const gpu::ContextOptions& options)
    : context(context_options_for(scene, options)), renderer(context), rays(scene.rays) {
  const auto t0 = std::chrono::steady_clock::now();
  // The default filter: linear (sparsecast sweep's "filter" rows: within 1/255 of the oracle on
  // the shared sweep volumes, and faster) where the device can; exact otherwise.
  if (scene.filter_auto)
    scene.settings.filter = renderer.auto_filter(scene.info.type);
  const bool want_sparse = scene.reader && scene.sparse;
  const bool streams = want_sparse && context.has_sparse();
  if (scene.ess_auto) scene.settings.ess = auto_ess_mode(context.is_cpu_device(), streams);
  // A dense volume without --block: auto_dense_block_size (1 or 2 on a CPU device where the maps
  // stay small, else 4), or 4 for --cells on (cell masks are made for 4^3 blocks). A streamed
  // brick file's comes from plan_stream.
  block = !scene.block_auto   ? scene.block
          : scene.cells == "on" ? 4u
                                : auto_dense_block_size(scene.info.dims, context.is_cpu_device(),
                                                        scene.settings.ess != EssMode::None);
  // Cell skipping (--cells): auto where it is measured to pay, a CPU device (lavapipe:
  // docs/benchmarks.md), for a dense integer volume with B = 4, and there per table
  // (CellMapImage::pays); `on` asks for it on any device and table. The renderer keeps a copy of
  // the voxels only where cells may be skipped.
  if (scene.cells == "on" && scene.settings.ess == EssMode::None)
    throw Error("--cells on skips cells inside occupied blocks: it needs --ess block, chebyshev or anisotropic");
  if (scene.cells == "on" && streams)
    throw Error("--cells on needs a dense volume (--residency dense): sparse residency has no cell map");
  renderer.allow_cell_skipping(scene.cells == "on" || (scene.cells == "auto" && context.is_cpu_device()));
  if (want_sparse && !context.has_sparse() && scene.sparse_required)
    throw Error("--residency sparse: the Vulkan device '" + context.device_name() +
                "' has no sparse 3D residency (lavapipe needs Mesa >= 24.2; use --residency dense)");
  if (want_sparse && !context.has_sparse()) {
    residency_note = "dense residency: the device has no sparse 3D residency";
    std::fprintf(stderr, "%s\n", residency_note.c_str());
    DenseVolume volume = scene.reader->read_level(0);
    volume.info.spacing = scene.info.spacing;
    if (const size_t n = replace_non_finite(volume))
      std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", n);
    renderer.upload_volume(volume, scene.mapping, block);
  } else if (!want_sparse) {
    renderer.upload_volume(scene.volume, scene.mapping, block);
  } else {
    start_stream(scene);
    setup_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return;
  }
  maps = renderer.set_lut(scene.lut);
  if (scene.cells == "on" && !renderer.cell_skipping_available())
    throw Error("--cells on needs a dense volume of an integer type of at most " +
                std::to_string(CellMapImage::kMaxVolumeBytes >> 20) + " MiB, with --block 4");
  scene.settings.cells = scene.cells == "on"                                                        ? CellSkipping::On
                         : scene.cells == "auto" && renderer.cell_skipping_available() ? CellSkipping::Auto
                                                                                        : CellSkipping::Off;
  setup_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void SceneRenderer::start_stream(const Scene& scene) {
  // The renderer's blocks are merged from the file's 4^3 summaries: no finer than those.
  if (!scene.block_auto && scene.block < scene.reader->header().block_size)
    throw Error("--block " + std::to_string(scene.block) + " is finer than the brick file's " +
                std::to_string(scene.reader->header().block_size) + "^3 block summaries: a streamed brick file takes 4, 8 "
                "or 16 (--block 1 and 2 are for volumes in memory: raw input, or --residency dense)");
  stream.reset();  // its worker stops before a new engine takes the renderer
  const ScvReader& reader = *scene.reader;
  const auto& h = reader.header();
  // The per-image limit: lavapipe reads above 2 GiB in one image crash (lavapipe-sparse.md),
  // and sparseAddressSpaceSize is what the device admits to.
  const auto& limits = context.properties().limits;
  StreamRequest request;
  request.budget_bytes = scene.budget_bytes ? scene.budget_bytes : device_heap_bytes(context) / 2;
  // Lavapipe: the pages that the process's memory mappings allow (gpu::Context::max_sparse_pages),
  // counted as if the whole budget were pages; the budget is lowered to them, saying so.
  const uint64_t page_bytes = uint64_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
  const uint64_t max_pages = context.max_sparse_pages();
  if (max_pages != UINT64_MAX && request.budget_bytes / page_bytes > max_pages) {
    request.budget_bytes = max_pages * page_bytes;
    std::fprintf(stderr,
                 "note: budget lowered to %llu MiB: lavapipe maps every resident page on its own and vm.max_map_count "
                 "allows about %llu pages here (sysctl -w vm.max_map_count=262144 raises it)\n",
                 (unsigned long long)(request.budget_bytes >> 20), (unsigned long long)max_pages);
  }
  request.image_limit = scene.max_image_bytes ? scene.max_image_bytes
                                              : std::min<uint64_t>(limits.sparseAddressSpaceSize, 2ull << 30);
  request.max_image_dimension = limits.maxImageDimension3D;
  request.max_images = shader::kMaxVolumeImages;
  request.block = scene.block_auto ? 0 : scene.block;
  request.apron = scene.settings.effects.apron_voxels();
  request.mapping = scene.mapping;
  request.prefix = opacity_prefix(scene.lut);
  request.camera = scene.camera;
  request.spacing = scene.info.spacing;
  request.width = scene.settings.width;
  request.height = scene.settings.height;
  request.frames = &scene.settings;  // the ray caster compiles while the stand-in uploads
  // One engine for every sparse render: it plans, uploads the stand-in (the first frame is
  // complete) and decodes the fine bricks on its worker while frames render. --progressive
  // draws frames as they arrive (cmd_render's loop); otherwise everything planned is made
  // resident before the one frame.
  stream = std::make_unique<VolumeStream>(renderer, reader, request, scene.lut);
  const StreamPlan& sp = stream->plan();
  level = sp.level;
  block = sp.block;
  rays = sp.rays;
  plan = sp.plan;
  overhead_bytes = sp.overhead_bytes;
  bytes_dense = uint64_t(make_brick_grid(h.dims, h.brick).brick_count()) * sp.page_bytes;
  residency_note = sp.note;
  std::fprintf(stderr, "%s\n", residency_note.c_str());
  if (sp.stand_in) coarse_level = sp.stand_in->level;
  volume_images = sp.split.images;
  if (!scene.progressive) stream->finish();
  const StreamProgress progress = stream->progress();
  coarse_bricks_resident = progress.stand_in_bricks;
  upload = stream->totals();
  upload.bricks_failed = progress.bricks_failed;
  upload.first_error = stream->first_error();
  plan.bricks_resident = progress.bricks_resident;
  plan.bricks_missing = plan.bricks_needed - progress.bricks_resident;
  if (!scene.progressive) warn_failed_bricks(upload.bricks_failed, upload.first_error);  // progressive: at its end
  maps = stream->last_maps();
}

}  // namespace sparsecast::app
