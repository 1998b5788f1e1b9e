#include "view/channel_list.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/default_tf.hpp"
#include "shared_types.h"
#include "util/error.hpp"
#include "view/histogram.hpp"

namespace sparsecast::view {
namespace {

bool has_table(const SceneDesc& d, uint32_t index) {
  for (const ChannelLook& l : d.channels.looks)
    if (l.index == index) return l.tf.has_value();
  return index == 0 && d.tf.has_value();  // --tf applies to channel 0 (resolve_channels)
}

}  // namespace

void cover_every_channel(Scene& scene) {
  if (!scene.reader || scene.channels.empty() || scene.desc.volume.range) return;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (uint32_t c = 0; c < scene.reader->channel_count(); ++c) {
    const auto [a, b] = scene.reader->channel_range(c);
    lo = std::min(lo, a), hi = std::max(hi, b);
  }
  // Only ever wider than the drawn channels' range (load_channels): never clamps a drawn value.
  lo = std::min(lo, scene.lo), hi = std::max(hi, scene.hi);
  if (lo == scene.lo && hi == scene.hi) return;
  scene.lo = lo, scene.hi = hi;
  scene.mapping = make_value_mapping(scene.info.type, lo, hi, shader::kLutSize);
  scene.tf = plain_ramp(lo, hi);
  build_tables(scene);
}

ChannelList::ChannelList(Scene& scene, unsigned bins, bool streamed)
    : reader_(scene.reader), streamed_(streamed), spacing_(scene.info.spacing), lo_(scene.lo), hi_(scene.hi), bins_(bins) {
  const ScvReader& reader = *reader_;
  // Every channel's look, by the scene layer's one rule (asked, else the file's, else the palette).
  ChannelsDesc every = scene.desc.channels;
  every.shown = std::vector<uint32_t>(reader.channel_count());
  for (uint32_t c = 0; c < reader.channel_count(); ++c) (*every.shown)[c] = c;
  std::vector<DrawnChannel> looks = resolve_channels(
      every, reader.channels(), [&](uint32_t c) { return reader.channel_range(c); }, scene.desc.tf, kMaxChannels);
  for (size_t k = 0; k < scene.channels.size(); ++k) {
    ViewChannel c;
    c.look = scene.channels[k];
    c.visible = true;
    if (k < scene.channel_volumes.size()) c.voxels = std::move(scene.channel_volumes[k]);
    list_.push_back(std::move(c));
  }
  scene.channel_volumes.clear();  // the renderer holds them; the list reads them again if needed
  for (DrawnChannel& look : looks) {
    const bool drawn = std::any_of(list_.begin(), list_.end(), [&](const ViewChannel& c) { return c.look.index == look.index; });
    if (!drawn) list_.push_back(ViewChannel{.look = std::move(look)});
  }
  for (ViewChannel& c : list_) {
    c.edited_table = has_table(scene.desc, c.look.index);
    if (c.edited_table) c.editor.emplace(c.look.tf, lo_, hi_);
    else rebuild(c);
  }
  load(list_[0]);
}

size_t ChannelList::drawn_count() const {
  return size_t(std::count_if(list_.begin(), list_.end(), [](const ViewChannel& c) { return c.visible; }));
}

void ChannelList::load(ViewChannel& c) {
  if (streamed_) {  // the stream reads the bricks it needs; the panel's bins from a small level
    if (c.histogram.empty()) {
      DenseVolume v = reader_->read_level(histogram_level(*reader_), c.look.index);
      replace_non_finite(v);
      c.histogram = panel_histogram(value_histogram(v, lo_, hi_), bins_);
    }
    return;
  }
  if (!c.voxels) {
    DenseVolume v = reader_->read_level(0, c.look.index);
    v.info.spacing = spacing_;
    replace_non_finite(v);  // as load_channels does (the renderer's rule for NaN and Inf)
    c.voxels = std::move(v);
  }
  if (c.histogram.empty()) c.histogram = panel_histogram(value_histogram(*c.voxels, lo_, hi_), bins_);
}

// The editor starts from the look's ramp with gamma 1 (a gamma curve is 257 points, too many to
// drag); editing it makes the channel's table the editor's.
void ChannelList::rebuild(ViewChannel& c) {
  const Vec3 rgb = c.look.color;
  c.look.tf = TransferFunction::window({rgb.x, rgb.y, rgb.z}, c.look.window.first, c.look.window.second, c.look.gamma);
  c.editor.emplace(TransferFunction::window({rgb.x, rgb.y, rgb.z}, c.look.window.first, c.look.window.second, 1.0), lo_,
                   hi_);
}

bool ChannelList::apply(const ChannelEdit& e, bool one_only) {
  if (e.index < 0 || size_t(e.index) >= list_.size())
    throw Error("channel " + std::to_string(e.index) + " is not in the list (0.." + std::to_string(list_.size() - 1) + ")");
  ViewChannel& c = list_[size_t(e.index)];
  // Checked before anything changes: a refused edit leaves the list as it was.
  ChannelLook look{.index = c.look.index, .color = e.color, .window = e.window, .gamma = e.gamma};
  validate(ChannelsDesc{.looks = {look}});
  const bool show = e.visible && *e.visible && !c.visible, hide = e.visible && !*e.visible && c.visible;
  if (show && drawn_count() >= shader::kMaxDrawnChannels)
    throw Error("at most " + std::to_string(shader::kMaxDrawnChannels) + " channels are drawn at once: hide one first");
  if (show && one_only)
    throw Error("shading, gradient opacity and 2D transfer functions draw one channel: turn them off to show another");
  if (hide && drawn_count() == 1) throw Error("at least one channel is drawn: show another before hiding this one");
  if (show || e.select) load(c);
  if (e.visible) c.visible = *e.visible;
  if (e.select) selected_ = size_t(e.index);
  if (e.color) c.look.color = *e.color;
  if (e.window) c.look.window = *e.window;
  if (e.gamma) c.look.gamma = *e.gamma;
  // A colour, window or gamma replaces an edited table, as going back does.
  if (e.color || e.window || e.gamma || e.back_to_window) {
    c.edited_table = false;
    rebuild(c);
  }
  return show || hide;
}

void ChannelList::table_edited() {
  ViewChannel& c = list_[selected_];
  c.edited_table = true;
  c.look.tf = c.editor->build();
}

std::vector<DrawnChannel> ChannelList::drawn() const {
  std::vector<DrawnChannel> out;
  for (const ViewChannel& c : list_)
    if (c.visible) out.push_back(c.look);
  return out;
}

std::vector<const DenseVolume*> ChannelList::volumes() {
  std::vector<const DenseVolume*> out;
  for (ViewChannel& c : list_)
    if (c.visible) {
      if (streamed_) throw Error("internal error: a streamed channel list has no volumes");
      load(c), out.push_back(&*c.voxels);
    }
  return out;
}

ChannelsDesc ChannelList::describe() const {
  ChannelsDesc d;
  d.shown.emplace();
  for (const ViewChannel& c : list_) {
    if (c.visible) d.shown->push_back(c.look.index);
    ChannelLook l{.index = c.look.index, .color = c.look.color, .window = c.look.window, .gamma = c.look.gamma};
    if (c.edited_table) l.tf = c.look.tf;
    d.looks.push_back(std::move(l));
  }
  std::sort(d.looks.begin(), d.looks.end(), [](const ChannelLook& a, const ChannelLook& b) { return a.index < b.index; });
  return d;
}

}  // namespace sparsecast::view
