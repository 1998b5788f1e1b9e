#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace sparsecast {

// An RGBA float image, row 0 at the top. Colours are premultiplied, composited over black.
struct ImageRGBA {
  unsigned width = 0, height = 0;
  std::vector<float> pixels;  // 4 floats per pixel

  ImageRGBA() = default;
  ImageRGBA(unsigned w, unsigned h) : width(w), height(h), pixels(size_t(w) * h * 4, 0.0f) {}
  float* at(unsigned x, unsigned y) { return &pixels[(size_t(y) * width + x) * 4]; }
  const float* at(unsigned x, unsigned y) const { return &pixels[(size_t(y) * width + x) * 4]; }
};

// The 8-bit value a PNG stores for a colour channel: round(clamp(c, 0, 1) * 255).
uint8_t quantize_channel(float c);

// Writes RGB 8-bit PNG (the colour over black; alpha is dropped). Atomic: temp file + rename.
void write_png(const ImageRGBA& image, const std::string& path);

// A PNG written a band of rows at a time (a tiled still: memory is one band, not the image),
// through AtomicFile; the bytes are write_png's for the same pixels.
class PngRowWriter {
 public:
  PngRowWriter(const std::string& path, unsigned width, unsigned height);
  ~PngRowWriter();  // without finish(): the temporary is removed
  PngRowWriter(const PngRowWriter&) = delete;
  PngRowWriter& operator=(const PngRowWriter&) = delete;
  // `rows` rows of 8-bit RGB (3 * width bytes each), the next ones of the image.
  void write_rows(const uint8_t* rgb, unsigned rows);
  void finish();  // all height rows written; renames the file into place

 private:
  struct State;
  State* state_;
};

// How far an image is from a reference, over the colour channels as the PNG shows them
// (clamped to [0, 1]; alpha is not shown): RMSE, max |difference|, PSNR = 20 log10(1 / RMSE)
// (infinite when equal), and the share of pixels with some channel off by more than 1/255.
struct ImageError {
  double rmse = 0, max_abs = 0, psnr_db = 0, share_over_1_255 = 0;
};
ImageError compare_images(const ImageRGBA& image, const ImageRGBA& reference);

// Reads an 8-bit RGB or RGBA PNG into 8-bit RGBA bytes (tests, golden images).
std::vector<uint8_t> read_png_rgba8(const std::string& path, unsigned& width, unsigned& height);

}  // namespace sparsecast
