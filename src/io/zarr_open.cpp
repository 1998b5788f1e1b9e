// Opening an OME-Zarr group or a Zarr array: which array (the level of the multiscale), which of
// its axes are z, y, x, channel and time, the spacing and origin. The chunks are read by
// zarr_source.cpp.
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/slab_source.hpp"
#include "io/chunk_store.hpp"
#include "io/zarr_array.hpp"
#include "io/zarr_metadata.hpp"

namespace sparsecast {

std::unique_ptr<SlabSource> make_zarr_source(std::shared_ptr<zarr::ChunkStore> store, zarr::ArrayMeta meta, VolumeInfo info, std::vector<uint64_t> position,
                                             int ax_x, int ax_y, int ax_z, nlohmann::json metadata,
                                             std::string description, std::vector<ChannelDisplay> channels);

namespace {

namespace fs = std::filesystem;

bool has(const fs::path& p) {
  std::error_code ec;
  // The name, not its target: a .zarray that is a symlink loop marks a Zarr directory, whose
  // read then names it and the loop (fs::exists would say "no such file").
  return fs::exists(fs::symlink_status(p, ec));
}

bool is_metadata_name(const fs::path& p) {
  const std::string n = p.filename().string();
  return n == ".zarray" || n == ".zattrs" || n == ".zgroup" || n == "zarr.json";
}

bool is_spatial(const zarr::Axis& a) {
  return a.type == "space" || (a.type.empty() && (a.name == "x" || a.name == "y" || a.name == "z"));
}
bool is_channel(const zarr::Axis& a) { return a.type == "channel" || (a.type.empty() && a.name == "c"); }
bool is_time(const zarr::Axis& a) { return a.type == "time" || (a.type.empty() && a.name == "t"); }

std::string join(const std::vector<uint64_t>& v) {
  std::string s;
  for (uint64_t x : v) s += (s.empty() ? "" : ", ") + std::to_string(x);
  return "[" + s + "]";
}

// The index a --channel or --timepoint option picks on an axis of `size`.
uint64_t pick(const std::optional<uint32_t>& option, uint64_t size, const char* flag, const char* noun, bool required,
              const std::string& what) {
  if (!option) {
    if (required && size > 1)
      throw Error(what + " has " + std::to_string(size) + " " + noun + "s: pass " + flag + " 0.." +
                  std::to_string(size - 1));
    return 0;
  }
  if (*option >= size)
    throw Error(what + ": " + flag + " " + std::to_string(*option) + " does not exist (it has " + std::to_string(size) +
                " " + noun + (size == 1 ? "" : "s") + ", 0.." + std::to_string(size - 1) + ")");
  return *option;
}

}  // namespace

bool is_zarr_path(const std::string& path) {
  if (zarr::is_url(path)) return true;  // what it is, the server says when it is opened
  const fs::path p(path);
  if (is_metadata_name(p)) return true;
  std::error_code ec;
  if (!fs::is_directory(p, ec)) return false;
  return has(p / ".zarray") || has(p / ".zgroup") || has(p / ".zattrs") || has(p / "zarr.json");
}

std::unique_ptr<SlabSource> open_zarr_source(const std::string& input, const RawReadOptions& options) {
  return open_zarr_source(zarr::open_store(input), input, options);
}

std::unique_ptr<SlabSource> open_zarr_source(std::shared_ptr<zarr::ChunkStore> store_ptr, const std::string& input,
                                             const RawReadOptions& options) {
  zarr::OpenedArray a = zarr::open_array(std::move(store_ptr), input, options);
  return make_zarr_source(std::move(a.store), std::move(a.meta), a.info, std::move(a.position), a.ax_x, a.ax_y, a.ax_z,
                          std::move(a.metadata), std::move(a.description), std::move(a.channels));
}

zarr::OpenedArray zarr::open_array(std::shared_ptr<zarr::ChunkStore> store_ptr, const std::string& input,
                                   const RawReadOptions& options) {
  zarr::ChunkStore& store = *store_ptr;
  std::string dir = input;
  if (zarr::is_url(dir)) {
    while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
    const std::string last = store.name(dir);
    if (is_metadata_name(last)) dir = store.parent(dir);
  } else if (is_metadata_name(fs::path(dir))) {
    dir = fs::path(dir).parent_path().empty() ? std::string(".") : fs::path(dir).parent_path().string();
  }
  const std::string what = "'" + dir + "'";
  // The node and its parent (an array's group, for its multiscale) probed at once over HTTP.
  if (const std::string up = store.parent(dir); !up.empty()) store.prefetch_node({dir, up});
  std::string node_type;
  const nlohmann::json attributes = zarr::read_attributes(store, dir, &node_type);
  std::optional<zarr::Multiscale> ms;
  size_t level = 0;
  std::string array_dir = dir;
  std::string group;
  if (node_type == "array") {
    // The array of one level given directly: its group's multiscale, when the parent has one that
    // lists it, still gives the axes and the transforms.
    if (options.level)
      throw Error("--level picks a dataset of an OME-Zarr group, and " + what +
                  " is an array: give the group's directory");
    const std::string parent = store.parent(dir);
    const std::string name = store.name(dir);
    std::string parent_type;
    const nlohmann::json pa = parent.empty() ? nlohmann::json::object() : zarr::read_attributes(store, parent, &parent_type);
    if (parent_type == "group")
      if (auto p = zarr::parse_multiscales(pa, "'" + parent + "'"))
        for (size_t i = 0; i < p->paths.size(); ++i)
          if (fs::path(p->paths[i]).lexically_normal() == fs::path(name)) {
            ms = p;
            level = i;
            group = parent;
          }
  } else if (node_type == "group" || (node_type.empty() && zarr::parse_multiscales(attributes, what))) {
    ms = zarr::parse_multiscales(attributes, what);
    if (!ms) throw Error(what + " is a Zarr group without OME-Zarr multiscales: give the path of an array in it");
    level = options.level.value_or(0);
    if (level >= ms->paths.size())
      throw Error(what + ": --level " + std::to_string(level) + " does not exist (the multiscale has " +
                  std::to_string(ms->paths.size()) + " level" + (ms->paths.size() == 1 ? "" : "s") + ", 0.." +
                  std::to_string(ms->paths.size() - 1) + ")");
    array_dir = store.join(dir, ms->paths[level]);
    group = dir;
    // Every level's metadata at once: the levels opened next (an index, its reader) read it cached.
    std::vector<std::string> paths;
    for (const std::string& p : ms->paths) paths.push_back(store.join(dir, p));
    store.prefetch_node(paths);
  } else {
    throw Error(what + " is neither a Zarr array nor a group (no .zarray, .zgroup or zarr.json with a node_type)");
  }
  zarr::ArrayMeta meta = zarr::read_array_meta(store, array_dir);
  const std::string awhat = "'" + array_dir + "'";
  const size_t n = meta.ndim();

  // Axes: the multiscale's, else v3 dimension_names, else the last three are z, y, x.
  std::vector<zarr::Axis> axes;
  if (ms && !ms->axes.empty()) {
    axes = ms->axes;
    if (axes.size() != n)
      throw Error(what + ": the multiscale has " + std::to_string(axes.size()) + " axes and the array " + awhat +
                  " " + std::to_string(n) + " dimensions");
  } else {
    axes.resize(n);
    for (size_t k = 0; k < n; ++k) axes[k].name = k < meta.dimension_names.size() ? meta.dimension_names[k] : "";
    const char* names[] = {"z", "y", "x"};
    for (size_t k = n >= 3 ? n - 3 : 0, j = n >= 3 ? 0 : 1; k < n; ++k, ++j) {
      axes[k].name = names[j];
      axes[k].type = "space";
    }
  }
  size_t space = 0;
  while (space < 3 && space < n && is_spatial(axes[n - 1 - space])) ++space;
  if (space < 2) throw Error(what + ": the last two axes are not spatial (y, x)");
  const int ax_x = int(n - 1), ax_y = int(n - 2), ax_z = space == 3 ? int(n - 3) : -1;
  std::vector<uint64_t> position(n, 0);
  int ch = -1, tp = -1;
  for (size_t k = 0; k + space < n; ++k) {
    const std::string axis = "axis " + std::to_string(k) + (axes[k].name.empty() ? "" : " (\"" + axes[k].name + "\")");
    if (is_channel(axes[k]) && ch < 0) {
      ch = int(k);
      position[k] = pick(options.channel, meta.shape[k], "--channel", "channel", false, awhat);
    } else if (is_time(axes[k]) && tp < 0) {
      tp = int(k);
      position[k] = pick(options.timepoint, meta.shape[k], "--timepoint", "timepoint", false, awhat);
    } else if (meta.shape[k] != 1) {
      throw Error(awhat + ": " + axis + " of size " + std::to_string(meta.shape[k]) +
                  " is neither a channel nor a time axis (shape " + join(meta.shape) +
                  "); only the last three axes (z, y, x) are read");
    }
  }
  if (options.channel && ch < 0) throw Error(awhat + " has no channel axis for --channel");
  if (options.timepoint && tp < 0) throw Error(awhat + " has no time axis for --timepoint");

  VolumeInfo info;
  info.type = voxel_type_for(meta.format.type);
  info.dims = {checked::to_u32(meta.shape[ax_x], awhat + ": the x size"),
               checked::to_u32(meta.shape[ax_y], awhat + ": the y size"),
               ax_z >= 0 ? checked::to_u32(meta.shape[ax_z], awhat + ": the z size") : 1u};
  checked::volume_bytes(info.dims, info.type, awhat + ": " + format_dims(info.dims));
  nlohmann::json md = nlohmann::json::object();
  nlohmann::json notes = nlohmann::json::array();
  md["format"] = ms ? "OME-Zarr " + (ms->version.empty() ? std::string("(no version)") : ms->version)
                    : "Zarr v" + std::to_string(meta.zarr_format) + " array";
  md["array"] = array_dir;
  md["dtype"] = meta.dtype;
  md["shape"] = meta.shape;
  md["chunks"] = meta.chunk;
  md["chunk_shape"] = meta.unit;  // what one decode reads (the inner chunk of a shard)
  md["sharded"] = meta.sharded;
  md["compressor"] = std::string(zarr::compressor_name(meta.codec.kind));
  nlohmann::json ax = nlohmann::json::array();
  for (const auto& a : axes) ax.push_back({{"name", a.name}, {"type", a.type}, {"unit", a.unit}});
  md["axes"] = ax;
  // Without --channel the source stands for every channel (the converter opens each in turn);
  // with it, for the one channel it reads.
  const uint64_t file_channels = ch >= 0 ? meta.shape[ch] : 1;
  const uint64_t channel_count = options.channel ? 1 : file_channels;
  if (channel_count > kMaxChannels)
    throw Error(awhat + " has " + std::to_string(channel_count) + " channels; a brick file holds at most " +
                std::to_string(kMaxChannels) + " (--channel N converts one)");
  if (ch >= 0 && options.channel) md["channel"] = position[ch];
  if (ch >= 0 && !options.channel && file_channels > 1) md["channels"] = file_channels;
  if (tp >= 0) md["timepoint"] = position[tp];
  if (!converts_exactly(meta.format.type))
    notes.push_back(std::string(sample_type_name(meta.format.type)) + " samples stored as " +
                    std::string(voxel_type_name(info.type)));
  if (!meta.fill_given) notes.push_back("fill_value null: missing chunks read as 0");
  std::string description = "zarr v" + std::to_string(meta.zarr_format) + " " + array_dir;
  if (ms) {
    md["group"] = group;
    md["level"] = level;
    md["levels"] = ms->paths.size();
    md["dataset_path"] = ms->paths[level];
    if (!ms->name.empty()) md["name"] = ms->name;
    const auto& s = ms->scale[level];
    const auto& t = ms->translation[level];
    if (!s.empty()) {
      if (s.size() != n)
        throw Error(what + ": the transformations of dataset " + std::to_string(level) + " have " +
                    std::to_string(s.size()) + " values for " + std::to_string(n) + " axes");
      const auto get = [&](const std::vector<double>& v, int a, double none) { return a >= 0 ? v[a] : none; };
      info.spacing = {s[ax_x], s[ax_y], get(s, ax_z, 1.0)};
      for (int a : {ax_x, ax_y, ax_z})
        if (a >= 0 && !(s[a] > 0 && std::isfinite(s[a])))
          throw Error(what + ": the scale of axis \"" + axes[a].name + "\" is not positive");
      // NGFF places voxel i at translation + scale * i: the centre of the voxel. A .scv origin is
      // the corner of voxel 0, half a voxel before its centre.
      info.origin = {t[ax_x] - info.spacing.x / 2, t[ax_y] - info.spacing.y / 2,
                     get(t, ax_z, 0.0) - (ax_z >= 0 ? info.spacing.z / 2 : 0.0)};
      for (int a = 0; a < 3; ++a)
        if (!std::isfinite(info.origin[a])) throw Error(what + ": the translation is not finite");
      md["scale"] = s;
      md["translation"] = t;
      if (std::any_of(t.begin(), t.end(), [](double v) { return v != 0; }))
        notes.push_back("origin = NGFF translation - spacing / 2 (translations place voxel centres)");
    }
    description = "ome-zarr " + group + " level " + std::to_string(level) + " (" + ms->paths[level] + ")";
  }
  const std::string ux = axes[ax_x].unit, uy = axes[ax_y].unit, uz = ax_z >= 0 ? axes[ax_z].unit : ux;
  md["units"] = {{"x", ux}, {"y", uy}, {"z", uz}};
  if (!ux.empty()) {
    if (ux == uy && ux == uz) notes.push_back("spacing in " + ux);
    else notes.push_back("spacing in x " + ux + ", y " + uy + ", z " + uz);
  }
  if (ch >= 0 && options.channel)
    notes.push_back("channel " + std::to_string(position[ch]) + " of " + std::to_string(meta.shape[ch]));
  if (tp >= 0 && meta.shape[tp] > 1)
    notes.push_back("timepoint " + std::to_string(position[tp]) + " of " + std::to_string(meta.shape[tp]));
  md["notes"] = notes;
  std::vector<ChannelDisplay> channels(channel_count);
  if (ms && ch >= 0) {
    const uint64_t first = options.channel ? position[ch] : 0;
    const std::vector<ChannelDisplay> omero = zarr::omero_channels(zarr::read_attributes(store, group), first + channel_count);
    for (uint64_t c = first; c < omero.size(); ++c) channels[c - first] = omero[c];
  }
  zarr::OpenedArray out;
  out.store = std::move(store_ptr);
  out.meta = std::move(meta);
  out.info = info;
  out.position = std::move(position);
  out.ax_x = ax_x, out.ax_y = ax_y, out.ax_z = ax_z;
  out.metadata = std::move(md);
  out.description = std::move(description);
  out.channels = std::move(channels);
  out.group = group;
  out.levels = ms ? ms->paths.size() : 1;
  out.level = level;
  return out;
}

}  // namespace sparsecast
