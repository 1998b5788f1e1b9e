#pragma once
// The channels of a scene (issue 28): which channels of a multi-channel volume are drawn, and
// each one's look -- a colour times a window with a gamma, or a whole transfer function. Parsed
// once from the command line (--channels, --channel-color, --channel-window, --channel-gamma)
// or the scene file ("channels", docs/scenes.md) into typed values; resolved against what the
// file says (core/channel.hpp) into the tables drawn.
#include <nlohmann/json.hpp>
#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/channel.hpp"
#include "core/transfer_function.hpp"
#include "core/vec.hpp"

namespace sparsecast {

// One channel's look as asked; every field optional (the file's or the default fills it).
struct ChannelLook {
  uint32_t index = 0;  // the channel of the file
  std::optional<bool> visible;
  std::optional<Vec3> color;                        // r, g, b in [0, 1]
  std::optional<std::pair<double, double>> window;  // lo < hi, data units
  std::optional<double> gamma;                      // > 0
  std::optional<TransferFunction> tf;               // replaces colour x window
  bool operator==(const ChannelLook& o) const;  // every field equal (colours and points exactly)
};

struct ChannelsDesc {
  // --channels 0,2: the channels drawn, in this order (overrides every look's `visible`).
  std::optional<std::vector<uint32_t>> shown;
  std::vector<ChannelLook> looks;  // at most one per index, sorted by index
  bool empty() const { return !shown && looks.empty(); }
  bool operator==(const ChannelsDesc&) const = default;
};

// `over` wins: its list of shown channels, and per channel field by field.
ChannelsDesc merge(const ChannelsDesc& over, const ChannelsDesc& under);
// Indices below kMaxChannels, no index twice, colours in [0, 1], windows lo < hi, gamma > 0.
void validate(const ChannelsDesc& channels);

// Option syntaxes: "0,2" (distinct indices); "I=R,G,B" (0..1) or "I=#RRGGBB"; "I=LO:HI"; "I=G".
std::vector<uint32_t> parse_channel_list(const std::string& text, const char* option = "--channels");
Vec3 parse_color(const std::string& text, const char* option);
void add_channel_options(CLI::App& cmd, ChannelsDesc& channels);

// The scene file's "channels": [{"index", "visible", "color", "window", "gamma",
// "transfer_function"}, ...] and "shown_channels": [..]; `where` names the file.
void channels_from_json(const nlohmann::json& doc, const std::string& where, ChannelsDesc& out);
void channels_to_json(const ChannelsDesc& channels, nlohmann::json& doc);

// A channel as drawn: its index in the file, its label and table.
struct DrawnChannel {
  uint32_t index = 0;
  std::string label;
  Vec3 color{1, 1, 1};
  std::pair<double, double> window{0, 1};
  double gamma = 1;
  TransferFunction tf;
};

// The channels drawn of a volume with `file` channels (file.size() >= 2): those shown (--channels,
// else the looks' and the file's `visible`, all by default), each with the look asked, else the
// file's colour and window, else default_channel_color and `range(index)` (the channel's value
// range); channel 0 takes `tf` when given (--tf applies to channel 0). Throws Error for an index
// out of range, no channel shown, or more shown than `max_drawn`.
std::vector<DrawnChannel> resolve_channels(const ChannelsDesc& asked, const std::vector<ChannelDisplay>& file,
                                           const std::function<std::pair<double, double>(uint32_t)>& range,
                                           const std::optional<TransferFunction>& tf, uint32_t max_drawn);

}  // namespace sparsecast
