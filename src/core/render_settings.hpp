#pragma once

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
// the table is opaque rather than transparent (SkipRule). The shader's kSpecBlend.
enum class BlendMode { Composite, Mip, Average, Additive, MinIp };
// "composite", "mip", "average", "additive", "minip"; throws Error naming `option` (--blend, or the scene key).
BlendMode parse_blend_mode(const std::string& text, const std::string& option = "--blend");
const char* blend_mode_name(BlendMode mode);
// Which samples a blend mode leaves unchanged, and so which table entries make a block worth
// sampling: entries of opacity > 0 (Transparent: every mode but MinIp) or < 1 (Opaque: MinIp).
enum class SkipRule { Transparent, Opaque };
SkipRule skip_rule(BlendMode mode);
enum class CellSkipping { Off, Auto, On };
Filter parse_filter(const std::string& text);  // "exact", "linear"; throws Error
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
  BlendMode blend = BlendMode::Composite;
  Effects effects;  // none by default (shading, gradient opacity and 2D tables: composite only)
  Clip clip;        // none by default: every ray samples its whole segment through the volume
};

// Checks ranges and finiteness (effects included); throws Error with a one-line reason.
void validate(const RenderSettings& settings);

}  // namespace sparsecast
