#include "scene/scene_desc.hpp"

#include <cmath>

#include "util/error.hpp"

namespace sparsecast {
namespace {

// `over`'s value where given, else `under`'s.
template <class T>
std::optional<T> pick(const std::optional<T>& over, const std::optional<T>& under) {
  return over ? over : under;
}


}  // namespace

SceneDesc merge(const SceneDesc& over, const SceneDesc& under) {
  SceneDesc m;
  if (!over.volume.path.empty()) {
    m.volume = over.volume;  // a volume named here comes with its own description
  } else {
    m.volume.path = under.volume.path;
    m.volume.dims = pick(over.volume.dims, under.volume.dims);
    m.volume.type = pick(over.volume.type, under.volume.type);
    m.volume.spacing = pick(over.volume.spacing, under.volume.spacing);
    m.volume.range = pick(over.volume.range, under.volume.range);
  }
  m.tf = pick(over.tf, under.tf);
  // A camera placed here (view, eye, at or up) replaces `under`'s whole; a projection given
  // alone (--fov, --ortho, --ortho-height) refines `under`'s camera.
  const CameraDesc& c = over.camera;
  if (c.view || c.eye || c.at || c.up) {
    m.camera = c;
  } else {
    m.camera = under.camera;
    m.camera.fov = pick(c.fov, under.camera.fov);
    m.camera.ortho = pick(c.ortho, under.camera.ortho);
    m.camera.ortho_height = pick(c.ortho_height, under.camera.ortho_height);
  }
  m.width = pick(over.width, under.width);
  m.height = pick(over.height, under.height);
  const QualityDesc &qo = over.quality, &qu = under.quality;
  m.quality = {pick(qo.sampling, qu.sampling), pick(qo.ess, qu.ess),     pick(qo.filter, qu.filter),
               pick(qo.cells, qu.cells),       pick(qo.block, qu.block), pick(qo.ert, qu.ert),
               pick(qo.ert_threshold, qu.ert_threshold), pick(qo.opacity_table, qu.opacity_table)};
  const ResidencyDesc &ro = over.residency, &ru = under.residency;
  m.residency = {pick(ro.mode, ru.mode), pick(ro.budget_bytes, ru.budget_bytes),
                 pick(ro.max_image_bytes, ru.max_image_bytes)};
  m.device = pick(over.device, under.device);
  m.blend = pick(over.blend, under.blend);
  m.channels = merge(over.channels, under.channels);
  m.clip = {pick(over.clip.box, under.clip.box), pick(over.clip.planes, under.clip.planes)};
  // Effects: the lower layer's effects with its overrides, then this layer's whole object, then
  // this layer's overrides.
  if (over.effects) m.effects = over.effects;
  else if (under.effects || under.effect_overrides.any()) m.effects = effective_effects(under);
  m.effect_overrides = over.effect_overrides;
  const OverlaysDesc &oo = over.overlays, &ou = under.overlays;
  m.overlays = {pick(oo.scale_bar, ou.scale_bar), pick(oo.axes, ou.axes), pick(oo.colorbar, ou.colorbar),
                pick(oo.unit, ou.unit)};
  m.description = over.description.empty() ? under.description : over.description;
  m.file = over.file.empty() ? under.file : over.file;
  return m;
}

Effects effective_effects(const SceneDesc& d) {
  Effects e = d.effects.value_or(Effects{});
  const EffectOverrides& o = d.effect_overrides;
  if (o.shading) e.shading = *o.shading;
  if (o.jitter) {
    e.jitter = o.jitter->on;
    if (o.jitter->has_seed) e.jitter_seed = o.jitter->seed;
  }
  if (o.gradient_points) {
    e.gradient_opacity = !o.gradient_points->empty();
    e.gradient_points = *o.gradient_points;
  }
  if (o.transfer_2d) {
    e.transfer_2d = o.transfer_2d->transfer_2d;
    e.transfer_2d_gradients = o.transfer_2d->transfer_2d_gradients;
    e.transfer_2d_rows = o.transfer_2d->transfer_2d_rows;
  }
  validate(e);
  return e;
}

void validate(const SceneDesc& d) {
  const QualityDesc& q = d.quality;
  // 2^-10: a sample every 1024 voxels along the major axis; below that n rounds to one sample.
  if (q.sampling && !(std::isfinite(*q.sampling) && *q.sampling >= 1.0 / 1024 && *q.sampling <= 1024))
    throw Error("sampling (--sampling) must be a number in [1/1024, 1024]");
  if (q.ert_threshold && !(std::isfinite(*q.ert_threshold) && *q.ert_threshold > 0 && *q.ert_threshold <= 1))
    throw Error("the ERT threshold (--ert-threshold) must be in (0, 1]");
  if (q.block && *q.block != 1 && *q.block != 2 && *q.block != 4 && *q.block != 8 && *q.block != 16)
    throw Error("the block size must be 1, 2, 4, 8 or 16 (--block)");
  if (d.camera.fov && !(std::isfinite(*d.camera.fov) && *d.camera.fov > 0 && *d.camera.fov < 180))
    throw Error("the field of view (--fov) must be in (0, 180) degrees");
  // World units: the volume's extent is at most 1e11 (load_scene), so a view 10x larger shows it as a dot.
  if (const auto& h = d.camera.ortho_height; h && !(std::isfinite(*h) && *h > 0 && *h <= 1e12))
    throw Error("the orthographic height (--ortho-height) must be a positive number of at most 1e12");
  if (d.volume.spacing) {
    const Vec3 s = *d.volume.spacing;
    for (int a = 0; a < 3; ++a)
      if (!(std::isfinite(s[a]) && s[a] > 0))  // how large: load_scene bounds the extent (1e11)
        throw Error("--spacing must be positive");
  }
  if ((d.width && (*d.width < 1 || *d.width > 16384)) || (d.height && (*d.height < 1 || *d.height > 16384)))
    throw Error("the image size (--size) must be within 1x1 and 16384x16384");
  if (d.effects) validate(*d.effects);
  validate(d.channels);
  validate(clip_of(d.clip));
}

Clip clip_of(const ClipDesc& d) {
  Clip c;
  c.box = d.box;
  if (d.planes) c.planes = *d.planes;
  return c;
}

ClipDesc clip_desc(const Clip& c) {
  ClipDesc d;
  d.box = c.box;
  if (!c.planes.empty()) d.planes = c.planes;
  return d;
}

}  // namespace sparsecast
