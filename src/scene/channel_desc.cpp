#include "scene/channel_desc.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <set>

#include "scene/option_syntax.hpp"
#include "util/error.hpp"

namespace sparsecast {
namespace {

template <class T>
std::optional<T> pick(const std::optional<T>& over, const std::optional<T>& under) {
  return over ? over : under;
}

ChannelLook& look_for(ChannelsDesc& d, uint32_t index) {
  auto it = std::lower_bound(d.looks.begin(), d.looks.end(), index,
                             [](const ChannelLook& l, uint32_t i) { return l.index < i; });
  if (it == d.looks.end() || it->index != index) it = d.looks.insert(it, ChannelLook{.index = index});
  return *it;
}

uint32_t parse_index(const std::string& text, const char* option) {
  char* end = nullptr;
  const unsigned long v = std::strtoul(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || text[0] == '-' || v >= kMaxChannels)
    throw Error(std::string(option) + ": '" + text + "' is not a channel index (0.." + std::to_string(kMaxChannels - 1) +
                ")");
  return uint32_t(v);
}

// "I=VALUE" -> (I, VALUE).
std::pair<uint32_t, std::string> split_assignment(const std::string& text, const char* option) {
  const size_t eq = text.find('=');
  if (eq == std::string::npos)
    throw Error(std::string(option) + " takes INDEX=VALUE (e.g. 1=" +
                (std::string(option) == "--channel-color" ? "#00ff00" : "0.8") + "), not '" + text + "'");
  return {parse_index(text.substr(0, eq), option), text.substr(eq + 1)};
}

double parse_number(const std::string& text, const char* option) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(v)) throw Error(std::string(option) + ": '" + text + "' is not a number");
  return v;
}

void check_look(const ChannelLook& l) {
  const std::string what = "channel " + std::to_string(l.index);
  if (l.color)
    for (int c = 0; c < 3; ++c)
      if (!(std::isfinite((*l.color)[c]) && (*l.color)[c] >= 0 && (*l.color)[c] <= 1))
        throw Error(what + ": colour components must be in [0, 1]");
  if (l.window && !(std::isfinite(l.window->first) && std::isfinite(l.window->second) && l.window->first < l.window->second))
    throw Error(what + ": the window must be LO:HI with LO < HI");
  if (l.gamma && !(std::isfinite(*l.gamma) && *l.gamma > 0 && *l.gamma <= 100))
    throw Error(what + ": gamma must be in (0, 100]");
}

using json = nlohmann::json;

double json_number(const json& v, const std::string& where) {
  if (!v.is_number() || !std::isfinite(v.get<double>())) throw Error(where + " must be a finite number");
  return v.get<double>();
}

}  // namespace

bool ChannelLook::operator==(const ChannelLook& o) const {
  const auto same_color = [](const std::optional<Vec3>& a, const std::optional<Vec3>& b) {
    return a.has_value() == b.has_value() && (!a || (a->x == b->x && a->y == b->y && a->z == b->z));
  };
  const auto same_tf = [](const std::optional<TransferFunction>& a, const std::optional<TransferFunction>& b) {
    if (a.has_value() != b.has_value()) return false;
    if (!a) return true;
    if (a->points.size() != b->points.size()) return false;
    for (size_t k = 0; k < a->points.size(); ++k)
      if (a->points[k].value != b->points[k].value || a->points[k].rgba != b->points[k].rgba) return false;
    return true;
  };
  return index == o.index && visible == o.visible && same_color(color, o.color) && window == o.window &&
         gamma == o.gamma && same_tf(tf, o.tf);
}

ChannelsDesc merge(const ChannelsDesc& over, const ChannelsDesc& under) {
  ChannelsDesc m = under;
  if (over.shown) m.shown = over.shown;
  for (const ChannelLook& o : over.looks) {
    ChannelLook& l = look_for(m, o.index);
    l.visible = pick(o.visible, l.visible);
    l.color = pick(o.color, l.color);
    l.window = pick(o.window, l.window);
    l.gamma = pick(o.gamma, l.gamma);
    l.tf = pick(o.tf, l.tf);
  }
  return m;
}

void validate(const ChannelsDesc& d) {
  if (d.shown) {
    if (d.shown->empty()) throw Error("--channels: no channel listed");
    std::set<uint32_t> seen;
    for (uint32_t i : *d.shown) {
      if (i >= kMaxChannels) throw Error("--channels: channel " + std::to_string(i) + " is beyond the last possible (63)");
      if (!seen.insert(i).second) throw Error("--channels: channel " + std::to_string(i) + " is listed twice");
    }
  }
  for (size_t k = 0; k < d.looks.size(); ++k) {
    if (d.looks[k].index >= kMaxChannels) throw Error("channel " + std::to_string(d.looks[k].index) + " is beyond 63");
    if (k > 0 && d.looks[k].index <= d.looks[k - 1].index) throw Error("channel " + std::to_string(d.looks[k].index) +
                                                                      " is described twice");
    check_look(d.looks[k]);
  }
}

std::vector<uint32_t> parse_channel_list(const std::string& text, const char* option) {
  std::vector<uint32_t> list;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    list.push_back(parse_index(text.substr(start, comma == std::string::npos ? std::string::npos : comma - start), option));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  ChannelsDesc check{.shown = list};
  validate(check);
  return list;
}

Vec3 parse_color(const std::string& text, const char* option) {
  std::string hex = text;
  if (!hex.empty() && hex[0] == '#') hex = hex.substr(1);
  if (hex.size() == 6 && std::all_of(hex.begin(), hex.end(), [](char c) { return std::isxdigit(uint8_t(c)); })) {
    const unsigned long v = std::strtoul(hex.c_str(), nullptr, 16);
    return {double((v >> 16) & 255) / 255.0, double((v >> 8) & 255) / 255.0, double(v & 255) / 255.0};
  }
  const Vec3 c = parse_vec3(text, option);
  for (int a = 0; a < 3; ++a)
    if (!(c[a] >= 0 && c[a] <= 1))
      throw Error(std::string(option) + ": colour '" + text + "' must be R,G,B in [0, 1] or #RRGGBB");
  return c;
}

void add_channel_options(CLI::App& cmd, ChannelsDesc& d) {
  cmd.add_option_function<std::string>(
      "--channels", [&d](const std::string& s) { d.shown = parse_channel_list(s); },
      "Channels drawn, e.g. 0,2 (default: every channel the file marks visible; at most 8 at once)");
  // INDEX=VALUE options, repeatable: `assign` sets the value on channel INDEX's look.
  const auto per_channel = [&cmd, &d](const std::string& name, const std::string& help,
                                      std::function<void(ChannelLook&, const std::string&)> assign) {
    cmd.add_option_function<std::vector<std::string>>(
           name,
           [&d, name, assign](const std::vector<std::string>& v) {
             for (const auto& s : v) {
               const auto [i, value] = split_assignment(s, name.c_str());
               assign(look_for(d, i), value);
             }
           },
           help)
        ->take_all();
  };
  per_channel("--channel-color",
              "A channel's colour, INDEX=R,G,B (0..1) or INDEX=#RRGGBB (default: the file's, else a palette)",
              [](ChannelLook& l, const std::string& v) { l.color = parse_color(v, "--channel-color"); });
  per_channel("--channel-window",
              "A channel's display window, INDEX=LO:HI in data units (default: the file's, else the channel's range)",
              [](ChannelLook& l, const std::string& v) { l.window = parse_range(v, "--channel-window"); });
  per_channel("--channel-gamma", "A channel's gamma, INDEX=G (default 1)", [](ChannelLook& l, const std::string& v) {
    l.gamma = parse_number(v, "--channel-gamma");
    check_look(l);
  });
}

void channels_from_json(const json& doc, const std::string& where, ChannelsDesc& out) {
  if (doc.contains("shown_channels")) {
    const json& s = doc["shown_channels"];
    if (!s.is_array()) throw Error(where + ": shown_channels must be a list of channel indices");
    std::vector<uint32_t> list;
    for (const json& i : s) {
      const double v = json_number(i, where + ": shown_channels");
      if (v < 0 || v >= kMaxChannels || v != std::floor(v)) throw Error(where + ": shown_channels holds a bad index");
      list.push_back(uint32_t(v));
    }
    out.shown = list;
  }
  if (!doc.contains("channels")) return;
  const json& list = doc["channels"];
  if (!list.is_array()) throw Error(where + ": channels must be a list of {\"index\": ...} objects");
  ChannelsDesc read;
  for (const json& c : list) {
    if (!c.is_object() || !c.contains("index")) throw Error(where + ": each of channels needs an \"index\"");
    const std::string w = where + ": channels";
    for (const auto& [key, value] : c.items())
      if (key != "index" && key != "visible" && key != "color" && key != "window" && key != "gamma" &&
          key != "transfer_function")
        throw Error(w + ": unknown key '" + key + "' (known: index, visible, color, window, gamma, transfer_function)");
    const double index = json_number(c["index"], w + ".index");
    if (index < 0 || index >= kMaxChannels || index != std::floor(index)) throw Error(w + ".index must be 0..63");
    ChannelLook l{.index = uint32_t(index)};
    if (c.contains("visible")) {
      if (!c["visible"].is_boolean()) throw Error(w + ".visible must be true or false");
      l.visible = c["visible"].get<bool>();
    }
    if (c.contains("color")) {
      const json& v = c["color"];
      if (!v.is_array() || v.size() != 3) throw Error(w + ".color must be [r, g, b]");
      l.color = Vec3{json_number(v[0], w + ".color"), json_number(v[1], w + ".color"), json_number(v[2], w + ".color")};
    }
    if (c.contains("window")) {
      const json& v = c["window"];
      if (!v.is_array() || v.size() != 2) throw Error(w + ".window must be [lo, hi]");
      l.window = std::pair{json_number(v[0], w + ".window"), json_number(v[1], w + ".window")};
    }
    if (c.contains("gamma")) l.gamma = json_number(c["gamma"], w + ".gamma");
    if (c.contains("transfer_function")) {
      if (!c["transfer_function"].is_object()) throw Error(w + ".transfer_function must be {\"points\": [...]}");
      l.tf = TransferFunction::from_json_text(c["transfer_function"].dump(), "in " + w);
    }
    read.looks.push_back(l);
  }
  std::sort(read.looks.begin(), read.looks.end(), [](const auto& a, const auto& b) { return a.index < b.index; });
  validate(read);
  out.looks = read.looks;
  validate(out);
}

void channels_to_json(const ChannelsDesc& d, json& doc) {
  if (d.shown) doc["shown_channels"] = *d.shown;
  if (d.looks.empty()) return;
  json list = json::array();
  for (const ChannelLook& l : d.looks) {
    json c = {{"index", l.index}};
    if (l.visible) c["visible"] = *l.visible;
    if (l.color) c["color"] = {l.color->x, l.color->y, l.color->z};
    if (l.window) c["window"] = {l.window->first, l.window->second};
    if (l.gamma) c["gamma"] = *l.gamma;
    if (l.tf) {
      json points = json::array();
      for (const auto& p : l.tf->points) points.push_back({p.value, p.rgba[0], p.rgba[1], p.rgba[2], p.rgba[3]});
      c["transfer_function"] = {{"points", points}};
    }
    list.push_back(c);
  }
  doc["channels"] = list;
}

std::vector<DrawnChannel> resolve_channels(const ChannelsDesc& asked, const std::vector<ChannelDisplay>& file,
                                           const std::function<std::pair<double, double>(uint32_t)>& range,
                                           const std::optional<TransferFunction>& tf, uint32_t max_drawn) {
  const auto count = uint32_t(file.size());
  const auto name_range = [&](uint32_t i) {
    return "channel " + std::to_string(i) + " is out of range: the volume has " + std::to_string(count) +
           (count == 1 ? " channel (0)" : " channels (0.." + std::to_string(count - 1) + ")");
  };
  for (const ChannelLook& l : asked.looks)
    if (l.index >= count) throw Error(name_range(l.index));
  const auto look = [&](uint32_t i) -> const ChannelLook* {
    for (const ChannelLook& l : asked.looks)
      if (l.index == i) return &l;
    return nullptr;
  };
  std::vector<uint32_t> shown;
  if (asked.shown) {
    for (uint32_t i : *asked.shown)
      if (i >= count) throw Error(name_range(i));
    shown = *asked.shown;
  } else {
    for (uint32_t i = 0; i < count; ++i) {
      const ChannelLook* l = look(i);
      if (l && l->visible ? *l->visible : file[i].visible) shown.push_back(i);
    }
  }
  if (shown.empty()) throw Error("no channel is visible: choose some with --channels");
  if (shown.size() > max_drawn)
    throw Error(std::to_string(shown.size()) + " channels are visible, but at most " + std::to_string(max_drawn) +
                " are drawn at once: choose them with --channels");
  std::vector<DrawnChannel> out;
  for (uint32_t i : shown) {
    const ChannelLook* l = look(i);
    DrawnChannel c;
    c.index = i;
    c.label = channel_label(file[i], i);
    c.color = l && l->color ? *l->color : file[i].color.value_or(default_channel_color(i, count));
    if (l && l->window) c.window = *l->window;
    else if (file[i].window) c.window = *file[i].window;
    else c.window = range(i);
    // A channel of one value: a window of width 1 above it keeps LO < HI (the value drawn transparent).
    if (!(c.window.first < c.window.second)) c.window.second = c.window.first + 1.0;
    c.gamma = l && l->gamma ? *l->gamma : 1.0;
    if (l && l->tf) c.tf = *l->tf;
    else if (i == 0 && tf) c.tf = *tf;
    else c.tf = TransferFunction::window({c.color.x, c.color.y, c.color.z}, c.window.first, c.window.second, c.gamma);
    out.push_back(std::move(c));
  }
  return out;
}

}  // namespace sparsecast
