// The one header that C++ and GLSL share: push-constant layout, binding numbers, specialisation-
// constant ids and constants. tests/test_shared_layout.cpp checks that the member offsets the GLSL
// compiler assigned (read back from the SPIR-V) equal the C++ offsetof values, so the two sides
// cannot drift apart silently.
#ifndef SPARSECAST_SHARED_TYPES_H
#define SPARSECAST_SHARED_TYPES_H

#ifdef __cplusplus
#include <cstdint>
namespace sparsecast::shader {
struct vec3 { float x, y, z; };
struct vec4 { float x, y, z, w; };
struct uvec2 { uint32_t x, y; };
struct uvec4 { uint32_t x, y, z, w; };
using uint = uint32_t;
#define SC_CONST constexpr uint32_t
#else
#define SC_CONST const uint
#endif

// Compute workgroup shape of the ray caster (one invocation per pixel).
SC_CONST kRayCastLocalSizeX = 8;
SC_CONST kRayCastLocalSizeY = 8;

// Number of entries of the transfer-function lookup table. Entry k holds the RGBA value of the
// transfer function at data value lo + k * (hi - lo) / (kLutSize - 1).
SC_CONST kLutSize = 4096;

// Descriptor bindings of the ray-cast pipeline (set 0).
SC_CONST kBindingVolume = 0;     // storage image (R8/R16_UNORM, R32F), read with imageLoad (manual trilinear)
SC_CONST kBindingLut = 1;        // storage image rgba32f, kLutSize x 1 (r, g, b, alpha per voxel step)
SC_CONST kBindingOutput = 2;     // storage image rgba32f, premultiplied colour over black
SC_CONST kBindingCounters = 3;   // storage buffer of uint counters (stats variant only)
SC_CONST kBindingSkipMap = 4;    // storage image r8ui over blocks: the occupancy map (block ESS) or the
                                 // Chebyshev distance map (Chebyshev ESS); see below
// A volume split along z into several images (a device limit per image, e.g. lavapipe's 2 GiB
// per sparse image): image k holds slices [k S, (k + 1) S] (one slice of overlap, so that a
// trilinear footprint never spans two images) and is bound at kBindingVolume (k = 0) or
// kBindingVolume1 + k - 1. S is RayCastParams.slab_depth (0: one image).
SC_CONST kMaxVolumeImages = 8;
SC_CONST kBindingVolume1 = 5;    // images 1 .. kMaxVolumeImages - 1 at bindings 5 .. 11
// Multi-resolution: where the budget leaves fine bricks out, a coarser pyramid level (one sparse
// image) stands in: the LOD map (R8_UINT over the renderer's blocks, 1 = sample the coarse level)
// says where. Both are read only in the kSpecMultiResolution variant.
SC_CONST kBindingCoarseVolume = 12;
SC_CONST kBindingLodMap = 13;
// Effects (issue 6): EffectParams, a storage buffer read only by variants that ask for an effect.
SC_CONST kBindingEffects = 14;
// The 2D transfer function (kSpecTransfer2D): rows x kLutSize vec4, row r the 1D table of the
// function at gradient magnitude EffectParams.transfer_2d_gradients[r].
SC_CONST kBindingLut2D = 15;
// The volume images again, as sampled images with a linear, clamp-to-edge sampler, for the
// linear filter (kSpecFilter): image k of a split volume at kBindingVolumeSampled + k.
SC_CONST kBindingVolumeSampled = 16;  // .. 23
// Anisotropic skipping (kSpecAnisotropic): per block up to 8 bytes, the distance map of each ray
// octant o (bit j of o set = the ray goes towards -j), the 8 maps stacked along z in one R8_UINT
// storage image (octant o's block (x, y, z) at texel (x, y, z + o d_M,z)).
SC_CONST kBindingOctantMap = 24;
// Cell skipping (kSpecCellMap): per 4^3 block the 125 bits of the trilinear cells its samples fall
// in, set where the table has opacity in the cell's value range (core/cell_map.hpp), RGBA32_UINT.
SC_CONST kBindingCellMap = 25;
// Anisotropic skipping's column runs (kSpecColumnRuns): per block and octant the empty blocks
// ahead along RayCastParams::column_axis, R8_UINT stacked as the octant map. A second image rather
// than a second channel: an RG8 texel made every anisotropic skip slower, runs used or not.
SC_CONST kBindingColumnMap = 26;
// Channels (kSpecChannels > 1): ChannelParams, a storage buffer. The channels drawn are stacked
// along z in the volume images (drawn channel k's slice z at slice z + slice_offset[k]); the
// table image has one row per drawn channel (row k: channel k's table).
SC_CONST kBindingChannels = 27;
SC_CONST kMaxDrawnChannels = 8;
// Channels with skipping: per block of the skip maps the channels a sample must fetch (R8_UINT,
// bit k: drawn channel k's table has opacity in the block's range; SkipMaps::channel_masks).
SC_CONST kBindingChannelMasks = 28;
// Tile culling (kFlagTileList): the workgroups dispatched, one uint each (tx | ty << 16), the
// dispatch's workgroup k tracing tile (tx, ty) of the frame's (or its tile's) 8x8 grid
// (render/tile_cull.hpp); a storage buffer.
SC_CONST kBindingTiles = 29;
// The list's dispatch is kTileListRow workgroups wide (more rows where it is longer: a device
// need not take more than 65535 along x), padded with 0xffffffff (a tile past any image: skipped).
SC_CONST kTileListRow = 32768;
// Neighbour texels (kSpecNeighbourTexels): a dense one-channel volume's copy whose texel (x, y, z)
// holds the volume's texels (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1) of slice z, the + 1
// clamped to the last texel (render/neighbour_texels.hpp): the exact filter's 8 fetches become
// 2. An RGBA image of the volume's format, read without a format qualifier.
SC_CONST kBindingNeighbours = 30;

// Specialisation-constant ids of the ray-cast pipeline.
SC_CONST kSpecCountSamples = 0;  // bool: count volume samples (stats variant, never timed)
SC_CONST kSpecEarlyRayTermination = 1;  // bool
SC_CONST kSpecEmptySpaceSkipping = 2;   // bool: read the skip map and leap over empty blocks
SC_CONST kSpecVolumeImages = 3;        // uint: images the volume is split into (1: no split code)
SC_CONST kSpecMultiResolution = 4;     // bool: blocks marked in the LOD map sample the coarse level
// Effects. Each is a specialisation constant, so that a scene that does not ask for an effect
// runs a pipeline in which the effect's code has been removed (no gradient is ever computed for
// an unshaded scene); `sparsecast sweep` measures that against a build without the code at all.
SC_CONST kSpecShading = 5;             // bool: Blinn-Phong from the gradient (central differences)
SC_CONST kSpecGradientOpacity = 6;     // bool: opacity times a table over gradient magnitude (2D TF)
SC_CONST kSpecJitter = 7;              // bool: per-pixel random offset of the first sample
SC_CONST kSpecTransfer2D = 8;          // bool: colour and opacity from a value x gradient-magnitude table
SC_CONST kSpecFilter = 9;              // uint: kFilterExact or kFilterLinear (core Filter)
SC_CONST kSpecAnisotropic = 10;        // bool: skipping reads the octant map (kBindingOctantMap)
SC_CONST kSpecCellMap = 11;            // bool: samples in transparent cells are stepped over (kBindingCellMap)
SC_CONST kSpecCellMargin = 12;         // float: the linear filter's cell margin, device part (raycast_common.glsl cellVisible)
SC_CONST kSpecColumnRuns = 13;         // bool: anisotropic skips also read the column map (column_runs_pay in skip_maps.hpp)
SC_CONST kSpecBlend = 14;              // uint: kBlendComposite .. kBlendIso (core BlendMode)
SC_CONST kSpecChannels = 15;           // uint: channels drawn, 1 .. kMaxDrawnChannels (1: no channel code)
// bool: the 2 to 4 channels drawn of a volume in memory are the components of one texel (an RG or
// RGBA image, exact filter, one image), read by one fetch per texel for every channel instead of
// one per channel; ChannelParams' offsets are then unread.
SC_CONST kSpecPackedChannels = 16;
// bool: the table's opacity is corrected for the view's nominal step (--opacity-correction table): no pow per sample.
SC_CONST kSpecOpacityTable = 17;
// bool: after a visible sample the next is taken without reading the skip map (every texel is
// resident: a dense volume; composite, one channel, no cells, one level). Exact: a sample in an
// empty block that is taken anyway contributes exactly nothing, as skipping it would.
SC_CONST kSpecVisibleRuns = 18;
// bool: the exact filter reads the neighbour texels (kBindingNeighbours): two fetches a sample
// instead of eight, the same eight values in the same formula (the same bits).
SC_CONST kSpecNeighbourTexels = 19;
SC_CONST kFilterExact = 0;
SC_CONST kFilterLinear = 1;
// How samples along a ray combine (core/render_settings.hpp BlendMode, the same order).
SC_CONST kBlendComposite = 0;
SC_CONST kBlendMip = 1;
SC_CONST kBlendAverage = 2;
SC_CONST kBlendAdditive = 3;
SC_CONST kBlendMinIp = 4;
SC_CONST kBlendIso = 5;
// Iso: halvings of the step before the first sample at or above the iso value (the crossing to
// 1/256 of a step).
SC_CONST kIsoBisections = 8;

// Skip maps hold, per block of B^3 voxels, a Chebyshev distance D in blocks to the nearest
// occupied block (0 = occupied). The occupancy map stores 0 (occupied) or 1 (empty): it is the
// distance map clamped at 1, so that block ESS (Eqn 8) and Chebyshev ESS (Eqn 11) share one code
// path, as the paper notes that the two equations agree for D = 1.
SC_CONST kMaxDistance = 255;

// Per-block value summaries: min and max over the block plus a one-voxel apron, quantised
// conservatively (min rounded down, max up) to 16 bits over the value range [lo, hi]; packed as
// min | max << 16 in one uint.
SC_CONST kBlockValueLevels = 65535;
// A packed range with min > max: a block whose apron touches a brick that is not resident in the
// sparse volume. The occupancy pass marks it empty, so no sample ever reads an unbound page.
SC_CONST kBlockNotResident = 0x0000ffffu;
// Several channels streamed (issue 28): channel c's range in a block whose apron touches a brick
// that is not bound for c (a brick that channel does not need, or one that could not be read). Also
// min > max, but only that channel is left out there (its bit of the channel masks clear: it adds
// nothing, in every blend mode); the other channels are still drawn. Built on the host only.
SC_CONST kChannelAbsent = 0x0000fffeu;

// Workgroup shapes of the map passes.
SC_CONST kOccupancyLocalSize = 4;   // 4x4x4 blocks per workgroup
SC_CONST kDistanceLocalSize = 64;   // rows per workgroup
SC_CONST kBindingOccMinMax = 0;     // occupancy pass: usampler3D block min/max
SC_CONST kBindingOccPrefix = 1;     // occupancy pass: uint prefix[kLutSize + 1] of (alpha > 0)
SC_CONST kBindingOccOutput = 2;     // occupancy pass: r8ui image
SC_CONST kBindingDistInput = 0;     // distance pass: r8ui image read
SC_CONST kBindingDistOutput = 1;    // distance pass: r8ui image written

// Flags in RayCastParams.flags.
SC_CONST kFlagOrthographic = 1u;
SC_CONST kFlagClip = 2u;  // clipping (raycast_clip.glsl): EffectParams' clip_* fields hold the clip
// A 1-D dispatch over the tiles listed at kBindingTiles (the others cleared to what a missing ray
// stores); without it the dispatch is the 2-D grid of the frame's (or its tile's) workgroups.
SC_CONST kFlagTileList = 4u;


// Counter slots in the counters buffer. Sample counts are 64-bit: low word plus a carry word
// (a frame of 4096x4096 rays can take more than 2^32 samples).
SC_CONST kCounterVolumeSamplesLow = 0;
SC_CONST kCounterVolumeSamplesHigh = 1;
SC_CONST kCounterMapSamplesLow = 2;
SC_CONST kCounterMapSamplesHigh = 3;
SC_CONST kCounterSkippedLow = 4;
SC_CONST kCounterSkippedHigh = 5;
SC_CONST kCounterRays = 6;
// Subgroup steps (stats variant): how many times a subgroup (a SIMD vector on lavapipe) ran the
// sample path and the map lookup, one count per subgroup step whatever its active lanes, so
// that samples / sample steps is the number of lanes doing useful work per vector step.
SC_CONST kCounterSampleStepsLow = 8;
SC_CONST kCounterSampleStepsHigh = 9;
SC_CONST kCounterMapStepsLow = 10;
SC_CONST kCounterMapStepsHigh = 11;
SC_CONST kCounterCount = 12;

// Push constants of the ray caster. Everything is in texel space of the volume: u in [0, d] per
// axis, texel i centred at i + 0.5 (Vulkan's unnormalised-coordinate convention). The host turns
// world coordinates (voxels times spacing) into texel space before filling this in.
struct RayCastParams {
  vec3 eye;             // ray origin of the centre pixel (perspective: the camera position), texel space
  float inv_block_size; // 1 / B of the skip maps, exact (B is a power of two): block coordinates are u * 1 / B
  vec3 forward;         // view direction (unit length in world space, mapped to texel space)
  float max_dim;        // max(d), for Eqn 2
  vec3 right;           // offset from the image centre to its right edge (direction or position)
  float sampling;       // sampling factor f of Eqn 2
  vec3 up;              // offset from the image centre to its top edge
  float ert_threshold;  // early ray termination at this accumulated opacity
  vec3 dims;            // volume dimensions d
  float lut_scale;      // table position = texel value * lut_scale + lut_offset
  vec3 coarse_dims;     // multi-resolution (kSpecMultiResolution): dims of the coarse level that
                        // stands in for missing bricks
  float coarse_scale;   // coarse texel = fine texel * coarse_scale
  uvec2 image_size;     // width, height in pixels
  float lut_offset;
  uint flags;           // kFlag*
  uint slab_depth;      // slices per volume image S of a split volume (0: one image)
  uint column_axis;     // anisotropic: the axis (0, 1, 2) of the octant map's column runs
  uint tile_x;          // a tile of a large still (render --size over the tile): the image's pixel
  uint tile_y;          // at output texel (0, 0); multiples of 8, so workgroups cover the same pixels
};

// Effect parameters (binding kBindingEffects, std430). Gradients are central differences of the
// sampled field at u +- 1 voxel per axis, in world units (divided by the spacing): a sample reads
// texels up to kEffectApronVoxels beyond its block, which is the apron that sparse residency must
// keep resident for shaded or gradient-opacity scenes (one voxel without them).
SC_CONST kMaxLights = 4;
SC_CONST kGradientLutSize = 256;
SC_CONST kEffectApronVoxels = 2;
SC_CONST kMaxTransfer2DRows = 8;
SC_CONST kMaxClipPlanes = 6;  // core/clip.hpp kMaxClipPlanes
struct EffectParams {
  vec4 material;       // ambient, diffuse, specular, shininess (Blinn-Phong)
  vec4 spacing;        // xyz: world size of one voxel (texel -> world); w: unused
  vec4 gradient_map;   // x: gradient-table index per unit |grad| (texel value per world unit);
                       // y: texel value -> data value factor (for reports); z: the iso value's table position
                       // (kBlendIso, iso_table_position); w: unused
  uvec4 counts;        // x: lights; y: jitter seed; zw: unused
  vec4 light_direction[kMaxLights];  // xyz: world direction towards the light (unit); w: 1 =
                                     // headlight (towards the eye along the ray), xyz ignored
  vec4 light_colour[kMaxLights];     // rgb intensity
  vec4 gradient_lut[kGradientLutSize / 4];  // opacity factors, entry k at |grad| = k / x above
  uvec4 transfer_2d;   // x: rows of the 2D transfer function (kSpecTransfer2D)
  vec4 transfer_2d_gradients[kMaxTransfer2DRows / 4];  // row r's gradient magnitude (data units
                                                       // per world unit), increasing
  // Clipping (read where RayCastParams.flags has kFlagClip; core/clip.hpp TexelClip, texel space):
  vec4 clip_box_lo;                    // xyz: the box's lower corner (clip_counts.y = 1)
  vec4 clip_box_hi;                    // xyz: its upper corner
  vec4 clip_planes[kMaxClipPlanes];    // xyz: unit normal m, w: offset; keeps dot(m, u) + w >= 0
  uvec4 clip_counts;                   // x: planes; y: 1 = the box clips; zw: unused
  // x: the table position below which table 0's lookups are exactly transparent (its entries
  // 0 .. n - 1 have opacity 0, n >= 2: position n - 1; else -1, below every position), set with
  // the table (RayCastPass::set_lut), read by the one-channel ray cast; yzw: unused.
  vec4 table_prefix;
};

// Where each drawn channel lies in the volume images (binding kBindingChannels, std430: the
// arrays' stride is 4 bytes, as in C++).
struct ChannelParams {
  uint slice_offset[kMaxDrawnChannels];         // first slice of drawn channel k in the volume images
  uint coarse_slice_offset[kMaxDrawnChannels];  // the same in the coarse stand-in (multi-resolution)
};

// Push constants of the occupancy pass.
struct OccupancyParams {
  uvec4 map_dims;  // xyz: block-grid dimensions
};

// Push constants of one separable pass of the Chebyshev distance transform.
struct DistanceParams {
  uvec4 map_dims;  // xyz: block-grid dimensions
  uvec4 pass;      // x: axis (0, 1, 2); y: 1 if the input is the occupancy map (0/1 values)
};

#ifdef __cplusplus
}  // namespace sparsecast::shader
#endif
#undef SC_CONST
#endif
