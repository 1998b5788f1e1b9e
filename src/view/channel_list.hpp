#pragma once
// The viewer's channels (issue 28 item 7), without a window (tested alone): every channel of a
// multi-channel brick file, drawn or not, each with its look (colour x window x gamma, or a table
// edited in the transfer-function editor) and, once read, its voxels and histogram. The scene's
// drawn channels (Scene::channels) and the volumes handed to VolumeRenderer::upload_channels are
// made from it (drawn(), volumes()): the list is the one place the viewer keeps them.
#include <array>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "io/scv_reader.hpp"
#include "scene/channel_desc.hpp"
#include "scene/scene.hpp"
#include "view/tf_model.hpp"

namespace sparsecast::view {

// One change to one channel, from the panel or a replayed `channel` event; fields not given stay.
struct ChannelEdit {
  int index = -1;  // position in the list (ChannelList::at)
  std::optional<bool> visible;
  std::optional<Vec3> color;
  std::optional<std::pair<double, double>> window;
  std::optional<double> gamma;
  bool select = false;          // the transfer-function editor edits this channel from now on
  bool back_to_window = false;  // drop an edited table: colour x window x gamma again
};

struct ViewChannel {
  DrawnChannel look;          // index in the file, label, colour, window, gamma, the table drawn
  bool visible = false;
  bool edited_table = false;  // look.tf is the editor's table (else colour x window x gamma)
  std::optional<TfModel> editor;
  std::vector<double> histogram;       // the panel's bins over [lo, hi] (empty until read)
  std::optional<DenseVolume> voxels;   // level 0, read when first drawn or selected (not streamed)
};

class ChannelList {
 public:
  // From a loaded scene of several channels: its drawn channels first (their order, their looks),
  // then the file's others, hidden, each with the look the scene asked for or the file's or the
  // palette's (resolve_channels). Takes the scene's channel volumes (the renderer has them).
  // `streamed`: the engine streams the channels (VolumeStream::set_channels), so a channel's
  // voxels are never read whole: its histogram comes from the level the scene's own comes from
  // (histogram_level: the finest of at most kDefaultTfSamples voxels), and volumes() is not used.
  ChannelList(Scene& scene, unsigned bins, bool streamed);

  size_t size() const { return list_.size(); }
  const ViewChannel& at(size_t k) const { return list_.at(k); }
  size_t selected() const { return selected_; }
  TfModel& editor() { return *list_[selected_].editor; }
  const std::vector<double>& histogram() const { return list_[selected_].histogram; }
  size_t drawn_count() const;

  // Applies an edit. Returns true when the set of drawn channels changed (the volumes must be
  // uploaded again); throws Error, changing nothing, for a refused one: the last channel hidden,
  // more than kMaxDrawnChannels drawn, a bad colour, window or gamma, or a second channel drawn
  // while `one_only` (shading, gradient opacity or a 2D function: they draw one channel).
  bool apply(const ChannelEdit& edit, bool one_only);
  // The selected channel's editor moved: its table is the editor's from now on.
  void table_edited();

  // The drawn channels in list order (what Scene::channels holds) and their voxels.
  std::vector<DrawnChannel> drawn() const;
  std::vector<const DenseVolume*> volumes();
  // The looks as a scene file keeps them: colour, window and gamma, or the edited table; every
  // channel, hidden ones too, so that a saved scene opens with the same list.
  ChannelsDesc describe() const;

 private:
  void load(ViewChannel& c);  // reads its voxels and histogram
  void rebuild(ViewChannel& c);  // the table and editor from colour x window x gamma

  std::shared_ptr<ScvReader> reader_;
  bool streamed_;
  Vec3 spacing_;
  double lo_, hi_;
  unsigned bins_;
  std::vector<ViewChannel> list_;
  size_t selected_ = 0;
};

// The value range [lo, hi] a viewer's table covers for a scene of several channels: every channel
// of the file (so a channel shown later is not clamped), unless the scene gave a range. Sets the
// scene's lo, hi, mapping and tables; before the renderer is made.
void cover_every_channel(Scene& scene);

}  // namespace sparsecast::view
