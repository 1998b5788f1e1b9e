#include "core/image.hpp"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

#include "util/atomic_file.hpp"
#include "util/error.hpp"

namespace sparsecast {

uint8_t quantize_channel(float c) {
  if (!(c > 0.0f)) return 0;  // also NaN
  if (c >= 1.0f) return 255;
  return uint8_t(std::lround(c * 255.0f));
}

void write_png(const ImageRGBA& image, const std::string& path) {
  if (image.width == 0 || image.height == 0) throw Error("cannot write an empty image");
  AtomicFile out(path);
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, &info);
    throw Error("libpng could not be initialised");
  }
  std::vector<uint8_t> row(size_t(image.width) * 3);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw Error("writing PNG '" + path + "' failed (partial output removed)");
  }
  png_init_io(png, out.handle());
  png_set_IHDR(png, info, image.width, image.height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (unsigned y = 0; y < image.height; ++y) {
    for (unsigned x = 0; x < image.width; ++x)
      for (int c = 0; c < 3; ++c) row[size_t(x) * 3 + c] = quantize_channel(image.at(x, y)[c]);
    png_write_row(png, row.data());
  }
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  out.commit();
}

struct PngRowWriter::State {
  std::string path;
  AtomicFile out;
  png_structp png = nullptr;
  png_infop info = nullptr;
  unsigned width, height, written = 0;
  State(const std::string& p, unsigned w, unsigned h) : path(p), out(p), width(w), height(h) {}
  ~State() { png_destroy_write_struct(&png, &info); }
};

PngRowWriter::PngRowWriter(const std::string& path, unsigned width, unsigned height) {
  if (width == 0 || height == 0) throw Error("cannot write an empty image");
  auto s = std::make_unique<State>(path, width, height);
  s->png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  s->info = s->png ? png_create_info_struct(s->png) : nullptr;
  if (!s->png || !s->info) throw Error("libpng could not be initialised");
  if (setjmp(png_jmpbuf(s->png))) throw Error("writing PNG '" + path + "' failed (partial output removed)");
  png_init_io(s->png, s->out.handle());
  // The same header, compression and filters as write_png, so the same bytes.
  png_set_IHDR(s->png, s->info, width, height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(s->png, s->info);
  state_ = s.release();
}

PngRowWriter::~PngRowWriter() { delete state_; }

void PngRowWriter::write_rows(const uint8_t* rgb, unsigned rows) {
  State& s = *state_;
  if (rows > s.height - s.written) throw Error("internal error: more PNG rows than the image has");
  if (setjmp(png_jmpbuf(s.png))) throw Error("writing PNG '" + s.path + "' failed (partial output removed)");
  for (unsigned r = 0; r < rows; ++r) png_write_row(s.png, const_cast<png_bytep>(rgb + size_t(r) * s.width * 3));
  s.written += rows;
}

void PngRowWriter::finish() {
  State& s = *state_;
  if (s.written != s.height) throw Error("internal error: a PNG finished before its last row");
  if (setjmp(png_jmpbuf(s.png))) throw Error("writing PNG '" + s.path + "' failed (partial output removed)");
  png_write_end(s.png, s.info);
  s.out.commit();
}

std::vector<uint8_t> read_png_rgba8(const std::string& path, unsigned& width, unsigned& height) {
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!file) throw Error("cannot open PNG '" + path + "'");
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw Error("libpng could not be initialised");
  }
  std::vector<uint8_t> pixels;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw Error("'" + path + "' is not a readable PNG");
  }
  png_init_io(png, file.get());
  png_read_info(png, info);
  width = png_get_image_width(png, info);
  height = png_get_image_height(png, info);
  png_set_expand(png);
  png_set_strip_16(png);
  png_set_gray_to_rgb(png);
  png_set_add_alpha(png, 0xff, PNG_FILLER_AFTER);
  png_read_update_info(png, info);
  pixels.resize(size_t(width) * height * 4);
  std::vector<png_bytep> rows(height);
  for (unsigned y = 0; y < height; ++y) rows[y] = &pixels[size_t(y) * width * 4];
  png_read_image(png, rows.data());
  png_destroy_read_struct(&png, &info, nullptr);
  return pixels;
}

ImageError compare_images(const ImageRGBA& image, const ImageRGBA& reference) {
  if (image.width != reference.width || image.height != reference.height)
    throw Error("compare_images: the images differ in size");
  ImageError e;
  double sum = 0;
  size_t over = 0;
  const size_t n = size_t(image.width) * image.height;
  for (size_t p = 0; p < n; ++p) {
    double worst = 0;
    for (int c = 0; c < 3; ++c) {
      const double a = std::clamp(double(image.pixels[4 * p + c]), 0.0, 1.0);
      const double b = std::clamp(double(reference.pixels[4 * p + c]), 0.0, 1.0);
      // A NaN channel (clamp lets it through) counts as the largest difference, never as none.
      const double d = std::isnan(a) || std::isnan(b) ? 1.0 : std::fabs(a - b);
      sum += d * d;
      worst = std::max(worst, d);
    }
    e.max_abs = std::max(e.max_abs, worst);
    if (worst > 1.0 / 255.0) ++over;
  }
  e.rmse = n ? std::sqrt(sum / double(3 * n)) : 0.0;
  e.psnr_db = e.rmse > 0 ? 20.0 * std::log10(1.0 / e.rmse) : INFINITY;
  e.share_over_1_255 = n ? double(over) / double(n) : 0.0;
  return e;
}

}  // namespace sparsecast
