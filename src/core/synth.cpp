#include "core/synth.hpp"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "util/atomic_file.hpp"
#include "util/error.hpp"

namespace sparsecast {
namespace {

// SplitMix64: tiny, well-mixed, specified bit for bit.
uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
double unit_double(uint64_t bits) { return double(bits >> 11) * 0x1.0p-53; }

// Stores a value in [0, 1] as the voxel type: uint8/uint16 full range, int16 as a CT-like
// range [-1000, 3000], float32 as is.
void store(VoxelType type, double v, uint8_t* out, size_t index) {
  v = std::clamp(v, 0.0, 1.0);
  switch (type) {
    case VoxelType::UInt8: out[index] = uint8_t(std::lround(v * 255.0)); break;
    case VoxelType::UInt16: {
      const uint16_t q = uint16_t(std::lround(v * 65535.0));
      std::memcpy(out + index * 2, &q, 2);
      break;
    }
    case VoxelType::Int16: {
      const int16_t q = int16_t(std::lround(v * 4000.0 - 1000.0));
      std::memcpy(out + index * 2, &q, 2);
      break;
    }
    case VoxelType::Float32: {
      const float q = float(v);
      std::memcpy(out + index * 4, &q, 4);
      break;
    }
  }
}

class Field : public SynthField {
 public:
  explicit Field(const SynthOptions& o) : o_(o) {}
  void fill_slice(uint32_t z, uint8_t* out) const override {
    size_t index = 0;
    for (uint32_t y = 0; y < o_.dims[1]; ++y) {
      prepare_row(y, z);
      for (uint32_t x = 0; x < o_.dims[0]; ++x) store(o_.type, value(x, y, z), out, index++);
    }
  }

 protected:
  virtual void prepare_row(uint32_t, uint32_t) const {}
  virtual double value(uint32_t x, uint32_t y, uint32_t z) const = 0;
  SynthOptions o_;
};

// Three nested spherical shells of decreasing brightness (1, 0.7, 0.4) around the centre.
class ShellsField : public Field {
 public:
  using Field::Field;

 protected:
  double value(uint32_t x, uint32_t y, uint32_t z) const override {
    const double cx = o_.dims[0] * 0.5, cy = o_.dims[1] * 0.5, cz = o_.dims[2] * 0.5;
    const double half = 0.5 * std::min({o_.dims[0], o_.dims[1], o_.dims[2]});
    const double r = std::sqrt(std::pow(x + 0.5 - cx, 2) + std::pow(y + 0.5 - cy, 2) +
                               std::pow(z + 0.5 - cz, 2)) / half;
    constexpr double radii[3] = {0.3, 0.6, 0.9};
    constexpr double amplitude[3] = {1.0, 0.7, 0.4};
    const double width = std::max(0.06, 2.5 / half);  // at least a couple of voxels thick
    double v = 0;
    for (int k = 0; k < 3; ++k)
      v = std::max(v, amplitude[k] * std::max(0.0, 1.0 - std::fabs(r - radii[k]) / width));
    return v;
  }
};

// Random balls with a quadratic falloff. Their count is chosen so that the expected fraction of
// covered voxels of a Poisson process, 1 - exp(-count * ball / volume), equals the occupancy.
class BlobsField : public Field {
 public:
  explicit BlobsField(const SynthOptions& o) : Field(o) {
    if (!(o.occupancy > 0.0 && o.occupancy < 1.0))
      throw Error("--occupancy must be in (0, 1)");
    const double min_extent = std::min({o.dims[0], o.dims[1], o.dims[2]});
    radius_ = std::max(1.5, 0.08 * min_extent);
    const double volume = double(o.dims[0]) * o.dims[1] * o.dims[2];
    const double ball = 4.0 / 3.0 * std::numbers::pi * radius_ * radius_ * radius_;
    const size_t count = size_t(std::ceil(-std::log1p(-o.occupancy) * volume / ball));
    uint64_t state = splitmix64(o.seed);
    for (size_t i = 0; i < count; ++i) {
      Blob b;
      double* coords[3] = {&b.x, &b.y, &b.z};
      for (int a = 0; a < 3; ++a) *coords[a] = unit_double(state = splitmix64(state)) * o.dims[a];
      b.amplitude = 0.5 + 0.5 * unit_double(state = splitmix64(state));
      blobs_.push_back(b);
    }
  }

 protected:
  void prepare_row(uint32_t y, uint32_t z) const override {
    row_.clear();
    for (const Blob& b : blobs_)
      if (std::fabs(y + 0.5 - b.y) < radius_ && std::fabs(z + 0.5 - b.z) < radius_) row_.push_back(&b);
  }
  double value(uint32_t x, uint32_t y, uint32_t z) const override {
    double v = 0;
    for (const Blob* b : row_) {
      const double dx = x + 0.5 - b->x, dy = y + 0.5 - b->y, dz = z + 0.5 - b->z;
      const double q = (dx * dx + dy * dy + dz * dz) / (radius_ * radius_);
      if (q < 1.0) v = std::max(v, b->amplitude * (1.0 - 0.8 * q));
    }
    return v;
  }

 private:
  struct Blob { double x, y, z, amplitude; };
  std::vector<Blob> blobs_;
  double radius_;
  static thread_local std::vector<const Blob*> row_;
};
thread_local std::vector<const BlobsField::Blob*> BlobsField::row_;

// Two octaves of smooth value noise on lattices of 16 and 5 voxels.
class NoiseField : public Field {
 public:
  using Field::Field;

 protected:
  double lattice(int64_t i, int64_t j, int64_t k, uint64_t octave) const {
    uint64_t h = splitmix64(o_.seed ^ (octave * 0x632BE59BD9B4E019ull));
    h = splitmix64(h ^ uint64_t(i));
    h = splitmix64(h ^ uint64_t(j));
    h = splitmix64(h ^ uint64_t(k));
    return unit_double(h);
  }
  double octave_value(double x, double y, double z, double period, uint64_t octave) const {
    const double fx = x / period, fy = y / period, fz = z / period;
    const int64_t ix = int64_t(std::floor(fx)), iy = int64_t(std::floor(fy)), iz = int64_t(std::floor(fz));
    auto smooth = [](double t) { return t * t * (3 - 2 * t); };
    const double tx = smooth(fx - ix), ty = smooth(fy - iy), tz = smooth(fz - iz);
    double acc = 0;
    for (int c = 0; c < 8; ++c) {
      const int dx = c & 1, dy = (c >> 1) & 1, dz = (c >> 2) & 1;
      const double w = (dx ? tx : 1 - tx) * (dy ? ty : 1 - ty) * (dz ? tz : 1 - tz);
      acc += w * lattice(ix + dx, iy + dy, iz + dz, octave);
    }
    return acc;
  }
  double value(uint32_t x, uint32_t y, uint32_t z) const override {
    return 0.7 * octave_value(x, y, z, 16.0, 0) + 0.3 * octave_value(x, y, z, 5.0, 1);
  }
};

// See SynthShape::Heart. Separable by construction (sums of per-axis terms, tabulated once), so
// that the 2048 x 2048 x 2612 case (11 G voxels) is synthesised in minutes, not hours.
class HeartField : public SynthField {
 public:
  explicit HeartField(const SynthOptions& o) : o_(o) {
    for (int a = 0; a < 3; ++a) {
      const double half = 0.5 * o.dims[a];
      body_[a].resize(o.dims[a]);
      wave_[a].resize(o.dims[a]);
      for (uint32_t i = 0; i < o.dims[a]; ++i) {
        const double p = (i + 0.5 - half) / (0.93 * half);  // body: |p|^4 summed < 1
        body_[a][i] = p * p * p * p;
        const double t = (i + 0.5) / o.dims[a];
        wave_[a][i] = std::sin(2 * std::numbers::pi * (7.0 + a) * t + a);  // tissue texture
        for (int c = 0; c < kChambers; ++c) {
          const double q = ((i + 0.5) / half - 1.0 - kCentre[c][a]) / kRadius[c][a];
          chamber_[c][a].push_back(q * q);
        }
      }
    }
    // The surface transitions take ~3 voxels of the smallest axis.
    sharpness_ = std::min({o.dims[0], o.dims[1], o.dims[2]}) / 24.0;
  }
  void fill_slice(uint32_t z, uint8_t* out) const override {
    size_t index = 0;
    for (uint32_t y = 0; y < o_.dims[1]; ++y) {
      const double body_yz = body_[1][y] + body_[2][z], wave_yz = wave_[1][y] * wave_[2][z];
      double chamber_yz[kChambers];
      for (int c = 0; c < kChambers; ++c) chamber_yz[c] = chamber_[c][1][y] + chamber_[c][2][z];
      for (uint32_t x = 0; x < o_.dims[0]; ++x, ++index) {
        const double inside = std::clamp((1.0 - body_[0][x] - body_yz) * sharpness_, 0.0, 1.0);
        if (inside <= 0.0) {
          store(o_.type, 0.0, out, index);
          continue;
        }
        double nearest = 1e9;
        for (int c = 0; c < kChambers; ++c) nearest = std::min(nearest, chamber_[c][0][x] + chamber_yz[c]);
        const double wall = std::clamp((nearest - 1.0) * sharpness_, 0.0, 1.0);  // 0 in a chamber
        const double tissue = 0.62 + 0.2 * wave_[0][x] * wave_yz;
        store(o_.type, inside * (wall * tissue + (1.0 - wall) * 0.12), out, index);
      }
    }
  }

 private:
  static constexpr int kChambers = 4;
  // Chamber centres and radii in units of the half extent (ventricles large, atria smaller).
  static constexpr double kCentre[kChambers][3] = {{-0.28, 0.05, -0.2}, {0.3, 0.0, -0.15}, {-0.25, -0.05, 0.5}, {0.28, -0.05, 0.5}};
  static constexpr double kRadius[kChambers][3] = {{0.36, 0.42, 0.5}, {0.3, 0.45, 0.46}, {0.29, 0.31, 0.24}, {0.27, 0.31, 0.24}};
  SynthOptions o_;
  std::vector<double> body_[3], wave_[3];
  std::vector<double> chamber_[kChambers][3];
  double sharpness_ = 1;
};

}  // namespace

SynthShape parse_synth_shape(const std::string& name) {
  if (name == "shells") return SynthShape::Shells;
  if (name == "blobs") return SynthShape::Blobs;
  if (name == "noise") return SynthShape::Noise;
  if (name == "heart") return SynthShape::Heart;
  throw Error("unknown synthetic shape '" + name + "' (expected shells, blobs, noise or heart)");
}

std::unique_ptr<SynthField> make_synth_field(const SynthOptions& options) {
  for (uint32_t d : options.dims)
    if (d == 0) throw Error("synthetic volume dimensions must be positive");
  switch (options.shape) {
    case SynthShape::Shells: return std::make_unique<ShellsField>(options);
    case SynthShape::Blobs: return std::make_unique<BlobsField>(options);
    case SynthShape::Noise: return std::make_unique<NoiseField>(options);
    case SynthShape::Heart: return std::make_unique<HeartField>(options);
  }
  throw Error("unknown synthetic shape");
}

DenseVolume synth_volume(const SynthOptions& options) {
  const auto field = make_synth_field(options);
  DenseVolume volume;
  volume.info.dims = options.dims;
  volume.info.type = options.type;
  volume.data.resize(volume.info.byte_size());
  const size_t slice_bytes = size_t(options.dims[0]) * options.dims[1] * voxel_size(options.type);
  tbb::parallel_for(uint32_t(0), options.dims[2], [&](uint32_t z) {
    field->fill_slice(z, volume.data.data() + z * slice_bytes);
  });
  return volume;
}

void synth_to_raw(const SynthOptions& options, const std::string& path,
                  const std::function<void(uint32_t)>& progress) {
  const auto field = make_synth_field(options);
  const size_t slice_bytes = size_t(options.dims[0]) * options.dims[1] * voxel_size(options.type);
  // A slab of up to 16 slices (or ~256 MiB) is filled in parallel, then written; memory stays
  // bounded by one slab whatever the depth.
  const uint32_t slab = uint32_t(std::clamp<size_t>((256u << 20) / slice_bytes, 1, 16));
  std::vector<uint8_t> buffer(slice_bytes * slab);
  AtomicFile out(path);
  for (uint32_t z0 = 0; z0 < options.dims[2]; z0 += slab) {
    const uint32_t count = std::min(slab, options.dims[2] - z0);
    tbb::parallel_for(uint32_t(0), count, [&](uint32_t i) {
      field->fill_slice(z0 + i, buffer.data() + i * slice_bytes);
    });
    out.write(buffer.data(), slice_bytes * count);
    if (progress) progress(z0 + count);
  }
  out.commit();
}

}  // namespace sparsecast
