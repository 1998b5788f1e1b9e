#include "scene/scene_renderer.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <limits>

#include "maps/block_grid.hpp"
#include "util/error.hpp"
#include "shared_types.h"
#include "stream/stream_plan.hpp"
#include "stream/volume_stream.hpp"

// SceneRenderer: the device, the renderer and (for brick files) the streaming engine for one
// Scene, with the choices made per device (filter, skipping mode, block size, cell skipping).
namespace sparsecast {

namespace {
std::unique_ptr<gpu::Context> context_for(const Scene& scene, gpu::ContextOptions options,
                                          std::unique_ptr<gpu::Context> made) {
  if (made && options.instance_extensions.empty() && !options.swapchain) {
    if (!options.quiet) made->print_device_line();
    return made;
  }
  options.device = scene.device;
  return std::make_unique<gpu::Context>(options);
}
}  // namespace

std::function<void()> early_context(const SceneDesc& desc, std::unique_ptr<gpu::Context>& out) {
  const gpu::DevicePreference device = desc.device.value_or(gpu::DevicePreference::Auto);
  return [device, &out] {
    try {
      out = std::make_unique<gpu::Context>(gpu::ContextOptions{.device = device, .quiet = true});
    } catch (const std::exception&) {
      out.reset();
    }
  };
}


SceneRenderer::SceneRenderer(const Scene& scene, const gpu::ContextOptions& options,
                             std::unique_ptr<gpu::Context> made)
    : owned_context(context_for(scene, options, std::move(made))), context(*owned_context), renderer(context), rays(scene.rays), spacing_(scene.info.spacing) {
  const auto t0 = std::chrono::steady_clock::now();
  choices = resolve_choices(scene, {context.is_cpu_device(), context.has_sparse(), renderer.filters_linearly(scene.info.type),
                                    NeighbourTexels::possible(context, scene.info)});
  settings = choices.settings;
  block = choices.block;
  const bool want_sparse = scene.reader && scene.sparse;
  // Cell skipping (--cells): the renderer keeps a copy of the voxels only where cells may be
  // skipped (CellMapImage::pays decides per table for auto).
  renderer.set_options({.cell_skipping = choices.allow_cell_skipping,
                        .neighbour_texels = choices.neighbour_texels,
                        .skip = skip_rule(settings, scene.mapping)});
  if (want_sparse && !context.has_sparse() && scene.sparse_required)
    throw Error("--residency sparse: the Vulkan device '" + context.device_name() +
                "' has no sparse 3D residency (lavapipe needs Mesa >= 24.2; use --residency dense)");
  if (want_sparse && !context.has_sparse()) {
    residency_note = "dense residency: the device has no sparse 3D residency";
    std::fprintf(stderr, "%s\n", residency_note.c_str());
    std::vector<DenseVolume> volumes;  // channel 0, or the channels drawn
    for (size_t k = 0; k < std::max<size_t>(1, scene.channels.size()); ++k) {
      volumes.push_back(scene.reader->read_level(0, scene.channels.empty() ? 0 : scene.channels[k].index));
      volumes.back().info.spacing = scene.info.spacing;
      if (const size_t n = replace_non_finite(volumes.back()))
        std::fprintf(stderr, "warning: %zu NaN/Inf voxels replaced by the finite min/max\n", n);
    }
    std::vector<const DenseVolume*> drawn;
    for (const DenseVolume& v : volumes) drawn.push_back(&v);
    renderer.upload_channels(drawn, scene.mapping, block);
  } else if (!scene.channels.empty() && !want_sparse) {
    std::vector<const DenseVolume*> channels;
    for (const DenseVolume& v : scene.channel_volumes) channels.push_back(&v);
    renderer.upload_channels(channels, scene.mapping, block);
  } else if (!want_sparse) {
    renderer.upload_volume(scene.volume, scene.mapping, block);
  } else {
    start_stream(scene, settings);
    setup_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return;
  }
  maps = renderer.set_lut(scene.lut);
  if (scene.cells == CellSkipping::On && !renderer.cells().available())
    throw Error("--cells on needs a dense volume of an integer type of at most " +
                std::to_string(CellMapImage::kMaxVolumeBytes >> 20) + " MiB, with --block 4");
  if (!renderer.cells().available()) settings.cells = CellSkipping::Off;
  setup_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void SceneRenderer::start_stream(const Scene& scene, const RenderSettings& frame_settings) {
  settings = frame_settings;
  // The renderer's blocks are merged from the file's 4^3 summaries: no finer than those.
  if (scene.block && *scene.block < scene.reader->header().block_size)
    throw Error("--block " + std::to_string(*scene.block) + " is finer than the brick file's " +
                std::to_string(scene.reader->header().block_size) + "^3 block summaries: a streamed brick file takes 4, 8 "
                "or 16 (--block 1 and 2 are for volumes in memory: raw input, or --residency dense)");
  stream.reset();  // its worker stops before a new engine takes the renderer
  const ScvReader& reader = *scene.reader;
  const auto& h = reader.header();
  // The per-image limit: lavapipe reads above 2 GiB in one image crash (lavapipe-sparse.md),
  // and sparseAddressSpaceSize is what the device admits to.
  const auto& limits = context.properties().limits;
  StreamRequest request;
  const uint64_t page_bytes = uint64_t(h.brick[0]) * h.brick[1] * h.brick[2] * voxel_size(h.type);
  const StreamBudget budget = stream_budget(scene.budget_bytes, context, page_bytes);
  request.budget_bytes = budget.bytes;
  request.image_limit = scene.max_image_bytes ? scene.max_image_bytes
                                              : std::min<uint64_t>(limits.sparseAddressSpaceSize, 2ull << 30);
  request.max_image_dimension = limits.maxImageDimension3D;
  request.max_images = shader::kMaxVolumeImages;
  request.block = scene.block.value_or(0);
  request.apron = settings.effects.apron_voxels();
  request.mapping = scene.mapping;
  // A file of several channels: the channels drawn, each its own residency (issue 28).
  if (reader.channel_count() > 1)
    for (const DrawnChannel& c : scene.channels) request.channels.push_back(c.index);
  request.prefix = stream_prefix(scene.lut, renderer.options().skip, uint32_t(std::max<size_t>(1, request.channels.size())));
  request.camera = scene.camera;
  request.spacing = scene.info.spacing;
  request.width = settings.width;
  request.height = settings.height;
  request.frames = &settings;  // the ray caster compiles while the stand-in uploads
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
  // The lowered budget matters only where it leaves something out: a plan that holds every
  // needed brick of level 0 is what any larger budget would hold.
  if (!budget.note.empty() && (sp.level > 0 || sp.plan.bricks_missing > 0)) std::fprintf(stderr, "%s\n", budget.note.c_str());
  std::fprintf(stderr, "%s\n", residency_note.c_str());
  if (sp.stand_in) coarse_level = sp.stand_in->level;
  volume_images = sp.split.images;
  settings.cells = CellSkipping::Off;  // sparse residency has no cell map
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

ViewRays SceneRenderer::rays_for(const Camera& camera, unsigned width, unsigned height) const {
  return stream ? stream->rays_for(camera, width, height) : make_view_rays(camera, spacing_, width, height);
}

void SceneRenderer::set_view(const Camera& camera) {
  if (stream) stream->set_view(camera);  // re-plans and pages the difference
}

void SceneRenderer::set_table(const std::vector<float>& lut) {
  if (stream) stream->set_transfer_function(lut);  // re-planned; drawn once its stand-in is resident
  else maps = renderer.set_lut(lut);
}

void SceneRenderer::show_channels(const Scene& scene) {
  if (!stream) throw Error("internal error: show_channels is for a streamed file (dense: upload_channels)");
  std::vector<uint32_t> channels;
  for (const DrawnChannel& c : scene.channels) channels.push_back(c.index);
  stream->set_channels(std::move(channels), scene.lut, scene.mapping);
  level = stream->plan().level;
  rays = stream->plan().rays;
  plan = stream->plan().plan;
}

bool SceneRenderer::pump(double slice_ms) { return stream && stream->pump(slice_ms).changed; }

// A pump also re-derives the level's block ranges and a map rebuild follows: costs that do not
// shrink with the batch (a quarter of a second on the pig heart). So bricks are bound as they are
// decoded with the maps deferred, and the maps are rebuilt and the bricks bound so far drawn once
// a second; meanwhile frames re-present the last image, leaving the cores to the decoding. While
// moving nothing is bound (the worker keeps decoding ahead, up to its backlog): a pump would cost
// frames their rate; except that a new table's stand-in is bound so that a point being dragged
// shows.
bool SceneRenderer::pump_interactive(bool moving, bool complete) {
  if (!stream) return false;
  const auto since = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  };
  if (moving) {
    if (!stream->table_pending() || since(last_maps_) < 0.3) return false;
    last_maps_ = std::chrono::steady_clock::now();
    return stream->pump(1e9, 512, false).changed;
  }
  if (!complete) stream->wait_ready(1024, 30.0);
  const StreamStep st = stream->pump(1e9, ~0ull, true);
  bound_since_draw_ += st.bricks_bound + st.stand_in_bound + st.bricks_unbound + st.stand_in_unbound;
  if (!st.changed && bound_since_draw_ == 0) return false;
  if (since(last_maps_) < 1.0 && !stream->progress().complete()) return false;  // once a second at most
  stream->rebuild_maps();
  last_maps_ = std::chrono::steady_clock::now();
  bound_since_draw_ = 0;
  return true;
}

StreamProgress SceneRenderer::progress() const {
  return stream ? stream->progress() : StreamProgress{};  // dense: everything resident, nothing pending
}

bool SceneRenderer::table_pending() const { return stream && stream->table_pending(); }

double SceneRenderer::plan_ms() const { return stream ? stream->timings().plan_ms : 0.0; }

void warn_failed_bricks(uint64_t failed, const std::string& first_error) {
  if (failed)
    std::fprintf(stderr, "warning: %llu bricks could not be read or bound and are not drawn (first: %s)\n",
                 (unsigned long long)failed, first_error.c_str());
}

namespace {
// The budget split of a streamed file of several channels (issue 28): per channel of the file, its
// bricks needed and resident at the level drawn and their bytes (pages); a hidden channel, or one
// whose bricks are all transparent, takes none.
nlohmann::json channel_pages_json(const Scene& scene, const SceneRenderer& gpu) {
  const SparseVolume& v = gpu.stream->volume();
  const LevelResidency& lv = v.drawn();
  const size_t n = lv.bricks.brick_count();
  const uint64_t page = gpu.stream->plan().page_bytes;
  nlohmann::json out = nlohmann::json::array();
  for (uint32_t c = 0; c < scene.reader->channel_count(); ++c) {
    const auto& drawn = v.channels();
    const auto at = std::find(drawn.begin(), drawn.end(), c);
    uint64_t resident = 0, needed = 0;
    if (at != drawn.end()) {
      const size_t k = size_t(at - drawn.begin());
      resident = uint64_t(std::count(lv.resident.begin() + k * n, lv.resident.begin() + (k + 1) * n, uint8_t(1)));
      needed = uint64_t(std::count(gpu.plan.needed.begin() + k * n, gpu.plan.needed.begin() + (k + 1) * n, uint8_t(1)));
    }
    out.push_back({{"index", c},
                   {"name", scene.reader->channels()[c].name},
                   {"drawn", at != drawn.end()},
                   {"bricks_needed", needed},
                   {"bricks_resident", resident},
                   {"bytes_resident", resident * page}});
  }
  return out;
}
}  // namespace

nlohmann::json residency_json(const Scene& scene, const SceneRenderer& gpu) {
  if (!gpu.stream)
    return {{"residency", "dense"}, {"residency_note", gpu.residency_note}, {"bytes_dense", scene.info.byte_size()},
            {"bytes_neighbour_texels", gpu.renderer.neighbour_texel_bytes()}};
  const double upload_s = gpu.upload.upload_ms * 1e-3, bind_s = gpu.upload.bind_ms * 1e-3;
  nlohmann::json out = {{"residency", "sparse"},
          {"residency_note", gpu.residency_note},
          {"level", gpu.level},
          {"volume_images", gpu.volume_images},
          {"coarse_level", gpu.stream->volume().multires() ? nlohmann::json(gpu.coarse_level) : nlohmann::json(nullptr)},
          {"coarse_bricks_resident", gpu.coarse_bricks_resident},
          {"blocks_drawn_coarser", gpu.stream->volume().multires() ? std::count(gpu.stream->volume().lod_map().begin(),
                                                                          gpu.stream->volume().lod_map().end(), uint8_t(1))
                                                             : 0},
          {"bricks_total", gpu.plan.needed.size()},
          {"bricks_occupied", gpu.plan.bricks_needed},
          {"bricks_resident", gpu.plan.bricks_resident},
          {"bricks_missing", gpu.plan.bricks_missing},
          {"bricks_failed", gpu.upload.bricks_failed},
          {"blocks_uncovered", gpu.stream->volume().uncovered_blocks()},
          {"bytes_dense", gpu.bytes_dense * std::max<size_t>(1, gpu.stream->volume().channels().size())},
          {"bytes_resident", gpu.stream->volume().resident_bytes()},
          {"budget_bytes", gpu.plan.budget_bytes},
          {"overhead_bytes", gpu.overhead_bytes},
          {"upload_mb_per_s", upload_s > 0 ? gpu.upload.bytes_uploaded / 1e6 / upload_s : 0.0},
          {"binds_per_s", bind_s > 0 ? gpu.upload.bricks_bound / bind_s : 0.0},
          {"upload_ms", gpu.upload.upload_ms},
          {"page_pool_bytes", gpu.stream->volume().pool_bytes()},
          {"upload_path", gpu.upload.direct ? "direct to mapped sparse memory (verified at start-up)"
                                            : "vkCmdCopyBufferToImage"},
          {"bind_ms", gpu.upload.bind_ms}};
  if (!gpu.stream->volume().channels().empty()) out["channels"] = channel_pages_json(scene, gpu);
  return out;
}

}  // namespace sparsecast
