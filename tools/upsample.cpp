// Benchmark helper: upsamples a raw volume by an integer factor with trilinear interpolation
// (texel-centre convention, clamp to edge), slice by slice, so that the shared previews of the
// paper's volumes can be rendered at the paper's resolution. Not part of the product.
//   upsample INPUT_WxHxD_type.raw FACTOR OUTPUT_DIR   -> OUTPUT_DIR/<name>_x<F>_<W'>x<H'>x<D'>_type.raw
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "io/raw_volume.hpp"

using namespace sparsecast;

int main(int argc, char** argv) {
  try {
    if (argc != 4) throw Error("usage: upsample INPUT.raw FACTOR OUTPUT_DIR");
    const DenseVolume in = read_raw_volume(argv[1], {});
    const int factor = std::stoi(argv[2]);
    if (factor < 1 || factor > 8) throw Error("factor must be 1..8");
    Dims out_dims;
    for (int a = 0; a < 3; ++a) out_dims[a] = in.info.dims[a] * factor;
    const std::string stem = std::filesystem::path(argv[1]).filename().string();
    const std::string type(voxel_type_name(in.info.type));
    const std::string base = stem.substr(0, stem.find("_" + std::to_string(in.info.dims[0]) + "x"));
    const std::string out_path = std::string(argv[3]) + "/" + base + "_x" + std::to_string(factor) +
                                 "_" + format_dims(out_dims) + "_" + type + ".raw";
    const size_t vs = voxel_size(in.info.type);
    std::vector<uint8_t> slice(static_cast<size_t>(out_dims[0]) * out_dims[1] * vs);
    AtomicFile out(out_path);
    auto coord = [&](uint32_t i, int a, int64_t& i0, int64_t& i1, double& f) {
      const double x = std::clamp((i + 0.5) / factor - 0.5, 0.0, double(in.info.dims[a] - 1));
      i0 = int64_t(std::floor(x));
      i1 = std::min<int64_t>(i0 + 1, in.info.dims[a] - 1);
      f = x - i0;
    };
    for (uint32_t z = 0; z < out_dims[2]; ++z) {
      int64_t z0, z1;
      double fz;
      coord(z, 2, z0, z1, fz);
      for (uint32_t y = 0; y < out_dims[1]; ++y) {
        int64_t y0, y1;
        double fy;
        coord(y, 1, y0, y1, fy);
        for (uint32_t x = 0; x < out_dims[0]; ++x) {
          int64_t x0, x1;
          double fx;
          coord(x, 0, x0, x1, fx);
          auto at = [&](int64_t xi, int64_t yi, int64_t zi) { return in.raw(xi, yi, zi); };
          const double c0 = (at(x0, y0, z0) * (1 - fx) + at(x1, y0, z0) * fx) * (1 - fy) +
                            (at(x0, y1, z0) * (1 - fx) + at(x1, y1, z0) * fx) * fy;
          const double c1 = (at(x0, y0, z1) * (1 - fx) + at(x1, y0, z1) * fx) * (1 - fy) +
                            (at(x0, y1, z1) * (1 - fx) + at(x1, y1, z1) * fx) * fy;
          const double v = c0 * (1 - fz) + c1 * fz;
          uint8_t* dst = &slice[(size_t(y) * out_dims[0] + x) * vs];
          switch (in.info.type) {
            case VoxelType::UInt8: *dst = uint8_t(std::lround(v)); break;
            case VoxelType::UInt16: { const uint16_t q = uint16_t(std::lround(v)); std::memcpy(dst, &q, 2); break; }
            case VoxelType::Int16: { const int16_t q = int16_t(std::lround(v)); std::memcpy(dst, &q, 2); break; }
            case VoxelType::Float32: { const float q = float(v); std::memcpy(dst, &q, 4); break; }
          }
        }
      }
      out.write(slice.data(), slice.size());
    }
    out.commit();
    std::printf("%s\n", out_path.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "upsample: error: %s\n", e.what());
    return 1;
  }
}
