#pragma once
// The typed scene description (issue 26): what a user asked for, from the command line or a
// scene file, each field typed and std::nullopt where it was not given. Both sources fill one
// SceneDesc each (scene_options.cpp, scene_json.cpp); merge() combines them by one rule; the
// scene's JSON form is written by one serialiser (to_json) and read by one parser (from_json).
// Paths and free text are the only strings.
#include <nlohmann/json.hpp>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/effects.hpp"
#include "core/overlay.hpp"
#include "core/render_settings.hpp"
#include "core/transfer_function.hpp"
#include "core/vec.hpp"
#include "core/volume.hpp"
#include "gpu/context.hpp"
#include "scene/channel_desc.hpp"
#include "scene/option_syntax.hpp"

namespace sparsecast {

// A choice that may be left to the program: `fixed` empty means "auto".
template <class T>
struct AutoOr {
  std::optional<T> fixed;
  bool is_auto() const { return !fixed.has_value(); }
  bool operator==(const AutoOr&) const = default;
};

struct VolumeDesc {
  std::string path;                 // empty: not given
  std::optional<Dims> dims;         // raw input only
  std::optional<VoxelType> type;    // raw input only
  std::optional<Vec3> spacing;      // overrides the file's
  std::optional<std::pair<double, double>> range;  // the value range the table covers
};

struct CameraDesc {
  std::optional<std::string> view;  // "+x" ... "-z" (parse_axis_view): fits the volume
  std::optional<Vec3> eye, at, up;
  std::optional<double> fov;        // degrees, (0, 180)
  std::optional<bool> ortho;
  std::optional<double> ortho_height;  // world units, > 0
};

struct QualityDesc {
  std::optional<double> sampling;
  std::optional<AutoOr<EssMode>> ess;
  std::optional<AutoOr<Filter>> filter;
  std::optional<CellSkipping> cells;  // Auto is a value of its own
  std::optional<unsigned> block;      // 1, 2, 4, 8, 16
  std::optional<bool> ert;
  std::optional<double> ert_threshold;
  std::optional<bool> opacity_table;  // --opacity-correction table (RenderSettings::opacity_table)
};

struct ResidencyDesc {
  std::optional<ResidencyMode> mode;
  std::optional<uint64_t> budget_bytes;
  std::optional<uint64_t> max_image_bytes;
};

// The command line's effect options, each overriding one part of the scene's effects.
struct EffectOverrides {
  std::optional<bool> shading;
  std::optional<JitterChoice> jitter;
  std::optional<std::vector<std::array<double, 2>>> gradient_points;  // empty: off
  std::optional<Effects> transfer_2d;  // its transfer_2d fields (transfer_2d false: off)
  bool any() const { return shading || jitter || gradient_points || transfer_2d; }
};

// Clipping (core/clip.hpp): the box (--clip or the scene's clip.box) and the planes (the
// scene's clip.planes), each given or not; merged field by field.
struct ClipDesc {
  std::optional<ClipBox> box;
  std::optional<std::vector<ClipPlane>> planes;
  bool operator==(const ClipDesc&) const = default;
};

// Overlays (core/overlay.hpp; issue 33): each drawn or not (none given: off), and the unit of the
// scale bar's label where the input does not say (or says otherwise).
struct OverlaysDesc {
  std::optional<bool> scale_bar, axes, colorbar;
  std::optional<LengthUnit> unit;
  bool operator==(const OverlaysDesc&) const = default;
};

struct SceneDesc {
  VolumeDesc volume;
  std::optional<TransferFunction> tf;  // 1D table; absent: a ramp over the upper 3/4 of the range
  CameraDesc camera;
  std::optional<unsigned> width, height;
  QualityDesc quality;
  ResidencyDesc residency;
  std::optional<gpu::DevicePreference> device;
  std::optional<BlendChoice> blend;  // how samples combine along a ray, iso's value (default composite)
  ChannelsDesc channels;           // which channels are drawn and how each looks (channel_desc.hpp)
  ClipDesc clip;                   // none given: no clipping
  std::optional<Effects> effects;  // the scene file's effects object, whole
  EffectOverrides effect_overrides;
  OverlaysDesc overlays;           // field by field in merge
  std::string description;  // free text, kept by saved scenes
  std::string file;         // the scene file it was read from (never an output; not written)
};

// The one precedence rule: `over` wins field by field, `under` fills what `over` leaves out,
// except that (a) a camera given in `over` replaces `under`'s camera whole (an orthographic scene
// renders in perspective with --eye), and (b) `under`'s volume section (dims, type, spacing,
// range) applies only to its own volume: when `over` names a volume, it comes with its own
// description. Effects: `over`'s overrides apply to `under`'s effects object (or the defaults).
// Used as merge(command line, merge(scene file, command defaults)).
SceneDesc merge(const SceneDesc& over, const SceneDesc& under);

// The effects the description asks for: the effects object with the overrides applied; checked.
Effects effective_effects(const SceneDesc& desc);

// Range checks of every number a user gives, the same for both sources (`validate` runs on the
// merged description too): sampling in [2^-10, 1024], ERT threshold in (0, 1], fov in (0, 180),
// ortho height positive and at most 1e12, spacing positive, block 1/2/4/8/16, image 1..16384,
// the clip (core/clip.hpp validate: finite, box lo < hi, non-zero normals, at most 6 planes).
void validate(const SceneDesc& desc);

// The scene file's JSON (docs/scenes.md) <-> SceneDesc. Paths in the file are relative to
// `folder`; `where` names the file in errors; unknown keys and wrong types are one-line errors
// naming the key. to_json writes every given field in full precision (what the viewer saves);
// from_json(to_json(d)) == d for every field to_json writes.
SceneDesc scene_desc_from_json(const nlohmann::json& doc, const std::filesystem::path& folder, const std::string& where);
SceneDesc read_scene_file(const std::string& path);
nlohmann::json to_json(const SceneDesc& desc);

// The clip as a Clip (what RenderSettings holds) and back.
Clip clip_of(const ClipDesc& desc);
ClipDesc clip_desc(const Clip& clip);

// Effects in the scene file's form and back (parse_effects_json checks what it reads).
Effects parse_effects_json(const nlohmann::json& effects, const std::string& where);
nlohmann::json effects_json(const Effects& effects);
// {"rows": [{"gradient": G, "points": [[v, r, g, b, a], ...]}, ...]} into `effects`.
void parse_transfer_2d_json(const nlohmann::json& value, const std::string& where, Effects& effects);

}  // namespace sparsecast
