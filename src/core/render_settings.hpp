#pragma once

#include <cstdint>
#include <string>

#include "core/clip.hpp"
#include "core/effects.hpp"

namespace sparsecast {

// Empty-space skipping: none, block (Eqns 6-8, one block per occupancy-map sample), Chebyshev
// (Eqns 9-11, many blocks per distance-map sample) or anisotropic (the same skip over a
// per-octant distance map: only the blocks ahead of the ray count, so the boxes are larger).
enum class EssMode { None, Block, Chebyshev, Anisotropic };
EssMode parse_ess_mode(const std::string& text);  // "none", "block", "chebyshev", "anisotropic"; throws Error
// --ess auto: anisotropic for a volume in memory on a CPU device (lavapipe: 1.06-1.21x over
// Chebyshev at B = 1, the octant maps built only for the octants a view uses; docs/benchmarks.md),
// Chebyshev elsewhere (a streamed brick file's budget would pay 8 bytes per block for octant maps).
EssMode auto_ess_mode(bool cpu_device, bool streamed);
const char* ess_mode_name(EssMode mode);

// How the ray caster interpolates the volume. Exact: trilinear interpolation in float from eight
// texel reads, as the CPU oracle does it (the same bits on every device). Linear: one filtered
// read through a sampler (hardware trilinear; its weights may be fixed point, e.g. 8 bits on
// lavapipe), faster and slightly different. Both keep empty-space skipping exact (a filtered
// value lies between the footprint's texels). The command line's default is linear where the
// device filters the volume's format (sparsecast sweep's "filter" rows measure the error).
enum class Filter { Exact, Linear };
// How the samples along a ray combine (issue 28), each sample first mapped through the table to
// (rgb, a). Composite: emission-absorption, front to back (Eqn 1's compositing). Mip: the sample
// of largest opacity a (the first of equals), drawn as (rgb a, a): with a windowed ramp, the
// maximum intensity projection of the windowed values. Average: the mean of (rgb a, a) over the
// ray's n samples (Eqn 2's n, through the volume; with a clip, the n' of them inside it). Additive: emission only, (rgb a, a) times the
// step length (in Eqn 3's units) summed along the ray and clamped to 1. A sample of opacity 0
// changes none of them (Mip keeps a strictly larger opacity; the sums add exactly 0), so every
// skipping mode stays exact; early ray termination stops Mip at a = 1 and Additive once all four
// sums reach 1, where no later sample can change the result. MinIp: the sample of smallest
// opacity, drawn as (rgb a, a); it compares transparencies t = 1 - a, interpolated in the table
// from 1 - a of the two entries, so that a sample between two fully opaque entries has t = 0
// exactly; a ray whose every sample is fully opaque is (rgb, 1) of the table's last entry. A
// fully opaque sample changes nothing there (a strictly larger t is kept), so MinIp skips where
// the table is opaque rather than transparent (SkipRule). Iso: the first sample whose value
// reaches the iso value V (RenderSettings::iso_value, data units; compared as table positions,
// iso_table_position) ends the ray; the crossing is refined by kIsoBisections halvings of the
// step before it (midpoints in blocks the maps mark empty are below V without a read), and the
// point found drawn opaque in the table's colour at V, shaded as --shading does (the scene turns
// shading on; effects.shading is required). Samples below V change nothing, so blocks whose
// range stays below V skip (SkipRule::AtLeast). The shader's kSpecBlend.
enum class BlendMode { Composite, Mip, Average, Additive, MinIp, Iso };
// A --blend value: the mode, and Iso's value (data units).
struct BlendChoice {
  BlendMode mode = BlendMode::Composite;
  double iso_value = 0;
};
// "composite", "mip", "average", "additive", "minip", "iso:VALUE" (VALUE a finite number); throws
// Error naming `option` (--blend, or the scene key).
BlendChoice parse_blend(const std::string& text, const std::string& option = "--blend");
const char* blend_mode_name(BlendMode mode);
std::string blend_text(BlendChoice blend);  // parse_blend's syntax: "mip", "iso:0.25" (shortest round trip)
// Which samples a blend mode leaves unchanged, and so which table entries make a block worth
// sampling: entries of opacity > 0 (Transparent: every mode but MinIp and Iso), < 1 (Opaque:
// MinIp), or from first_entry on (AtLeast: Iso, first_entry = floor(V's table position) - 1,
// clamped to the table: a block whose table range ends below it holds values below V by at
// least one entry's width, far more than float rounding of its samples).
struct SkipRule {
  enum class Kind : uint8_t { Transparent, Opaque, AtLeast };
  Kind kind = Kind::Transparent;
  uint32_t first_entry = 0;
  bool operator==(const SkipRule&) const = default;
};
// The table position of a data value (entry k at lo + k (hi - lo) / (N - 1)), unclamped, in
// double; the shader compares a sample's float table position against its float.
double iso_table_position(double value, const ValueMapping& mapping);
enum class CellSkipping { Off, Auto, On };
Filter parse_filter(const std::string& text);  // "exact", "linear"; throws Error
// --opacity-correction: "exact" (false) or "table" (true, RenderSettings::opacity_table); throws Error naming `option`.
bool parse_opacity_correction(const std::string& text, const std::string& option);
const char* filter_name(Filter filter);

// Quality settings shared by the GPU renderer and the CPU oracle.
struct RenderSettings {
  unsigned width = 512, height = 512;
  double sampling = 1.0;  // f of Eqn 2
  bool early_ray_termination = true;
  double ert_threshold = 0.99;  // rays stop once accumulated opacity reaches this
  EssMode ess = EssMode::None;
  Filter filter = Filter::Exact;  // the oracle is always exact
  // Cell skipping (core/cell_map.hpp): samples in trilinear cells that the table makes
  // transparent are not fetched; the same bits. Dense integer volumes only (the renderer's
  // cell_skipping_available); elsewhere it is ignored. Auto: where the table leaves at least
  // a quarter of the cells of the blocks with visible cells transparent (CellMapImage::pays).
  CellSkipping cells = CellSkipping::Off;
  // Opacity correction (a quality mode, composite only): false, the exact one, each sample's
  // interpolated opacity a corrected for its ray's step s as 1 - (1 - a)^s (what the oracle does);
  // true (--opacity-correction table), as VTK does it: the table's entries corrected once for the
  // view's nominal step (the central ray's, without Eqn 2's rounding up) and a sample's interpolated
  // entry used as it is (no pow per sample: 0.83x the dense head's frame on lavapipe). The
  // difference: interpolation after correction instead of before, and rays whose step differs from
  // the nominal one (sparsecast sweep's "opacity" rows measure it). Skipping stays exact within the
  // mode (a corrected entry is > 0 exactly where the entry is).
  bool opacity_table = false;
  BlendMode blend = BlendMode::Composite;
  double iso_value = 0;  // Iso: the surface's value, in data units
  Effects effects;  // none by default (shading, gradient opacity and 2D tables: composite only; Iso shades)
  Clip clip;        // none by default: every ray samples its whole segment through the volume
};

// Sets the blend mode and iso value, and the shading that goes with them (the one rule for the
// scene, the viewer and scripts): iso is drawn shaded, so choosing it turns shading on; leaving
// iso for a mode other than composite turns it off again (those modes refuse it); composite keeps
// what it has.
void set_blend(RenderSettings& settings, BlendChoice blend);

// The rule of a frame's blend mode (Iso's entry from settings.iso_value over `mapping`).
SkipRule skip_rule(const RenderSettings& settings, const ValueMapping& mapping);

// Checks ranges and finiteness (effects included); throws Error with a one-line reason.
void validate(const RenderSettings& settings);

}  // namespace sparsecast
