#include "core/overlay.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "util/error.hpp"

namespace sparsecast {
namespace {

// A 5x7 bitmap font of the few glyphs the overlays write (digits, sign, point, exponent, the unit
// names and x/y/z), rows top to bottom, bit 4 the left column. Embedded rather than a Debian font
// library (FreeType + a font package): the labels are a dozen glyphs, and a bitmap gives the same
// pixels on every machine and in every tile, which tiled == untiled and the movie == render tests
// rely on; FreeType's anti-aliasing would make them depend on the library's version.
struct Glyph {
  const char* utf8;
  std::array<uint8_t, 7> rows;
};
constexpr Glyph kGlyphs[] = {
    {"0", {0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E}}, {"1", {0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E}},
    {"2", {0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F}}, {"3", {0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E}},
    {"4", {0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02}}, {"5", {0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E}},
    {"6", {0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E}}, {"7", {0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08}},
    {"8", {0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E}}, {"9", {0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C}},
    {".", {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C}}, {"-", {0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00}},
    {"+", {0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00}}, {"e", {0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E}},
    {"m", {0x00, 0x00, 0x1A, 0x15, 0x15, 0x11, 0x11}}, {"n", {0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11}},
    {"c", {0x00, 0x00, 0x0E, 0x10, 0x10, 0x11, 0x0E}}, {"u", {0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D}},
    {"i", {0x04, 0x00, 0x0C, 0x04, 0x04, 0x04, 0x0E}}, {"t", {0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06}},
    {"s", {0x00, 0x00, 0x0E, 0x10, 0x0E, 0x01, 0x1E}}, {"x", {0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11}},
    {"y", {0x00, 0x00, 0x11, 0x11, 0x0F, 0x01, 0x0E}}, {"z", {0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F}},
    {"\xC2\xB5", {0x00, 0x00, 0x11, 0x11, 0x13, 0x1D, 0x10}},  // µ
    {" ", {0, 0, 0, 0, 0, 0, 0}},
};
constexpr std::array<uint8_t, 7> kUnknownGlyph = {0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F};
constexpr int kGlyphW = 5, kGlyphH = 7, kAdvance = 6;  // one blank column between glyphs

// The glyphs of a UTF-8 text, one per character.
std::vector<std::array<uint8_t, 7>> glyphs_of(const std::string& text) {
  std::vector<std::array<uint8_t, 7>> out;
  for (size_t i = 0; i < text.size();) {
    bool found = false;
    for (const Glyph& g : kGlyphs) {
      const size_t n = std::char_traits<char>::length(g.utf8);
      if (text.compare(i, n, g.utf8) == 0) {
        out.push_back(g.rows);
        i += n;
        found = true;
        break;
      }
    }
    if (!found) {
      out.push_back(kUnknownGlyph);
      ++i;
      while (i < text.size() && (uint8_t(text[i]) & 0xC0) == 0x80) ++i;  // the rest of a UTF-8 character
    }
  }
  return out;
}

// The tile being drawn: pixels are addressed in whole-image coordinates and kept where they fall
// inside the tile.
struct Canvas {
  ImageRGBA& tile;
  int x0, y0;
  void set(int x, int y, std::array<double, 3> rgb) const {
    const int tx = x - x0, ty = y - y0;
    if (tx < 0 || ty < 0 || tx >= int(tile.width) || ty >= int(tile.height)) return;
    float* p = tile.at(unsigned(tx), unsigned(ty));
    for (int k = 0; k < 3; ++k) p[k] = float(rgb[k]);
    p[3] = 1.0f;  // opaque (premultiplied: the colour itself)
  }
  void rect(int x, int y, int w, int h, std::array<double, 3> rgb) const {
    // Only the part inside the tile is visited.
    const int xa = std::max(x, x0), xb = std::min(x + w, x0 + int(tile.width));
    const int ya = std::max(y, y0), yb = std::min(y + h, y0 + int(tile.height));
    for (int yy = ya; yy < yb; ++yy)
      for (int xx = xa; xx < xb; ++xx) set(xx, yy, rgb);
  }
};

constexpr std::array<double, 3> kWhite{1, 1, 1}, kBlack{0, 0, 0};

int text_width(const std::string& text, int s) {
  const int n = int(glyphs_of(text).size());
  return n ? (n * kAdvance - 1) * s : 0;
}

// Text with its top-left corner at (x, y), glyph pixels s x s, with a black shadow one s to the
// right and below so that it reads on a bright volume.
void draw_text(const Canvas& c, int x, int y, int s, const std::string& text, std::array<double, 3> rgb) {
  const auto glyphs = glyphs_of(text);
  for (int pass = 0; pass < 2; ++pass) {
    const int off = pass == 0 ? s : 0;
    for (size_t g = 0; g < glyphs.size(); ++g)
      for (int r = 0; r < kGlyphH; ++r)
        for (int col = 0; col < kGlyphW; ++col)
          if (glyphs[g][r] & (0x10 >> col))
            c.rect(x + (int(g) * kAdvance + col) * s + off, y + r * s + off, s, s, pass == 0 ? kBlack : rgb);
  }
}

// A segment of width about 2 * half (pixels whose centre is within `half` of it).
void draw_segment(const Canvas& c, double ax, double ay, double bx, double by, double half, std::array<double, 3> rgb) {
  const int xa = int(std::floor(std::min(ax, bx) - half - 1)), xb = int(std::ceil(std::max(ax, bx) + half + 1));
  const int ya = int(std::floor(std::min(ay, by) - half - 1)), yb = int(std::ceil(std::max(ay, by) + half + 1));
  const double dx = bx - ax, dy = by - ay, len2 = dx * dx + dy * dy;
  for (int y = ya; y <= yb; ++y)
    for (int x = xa; x <= xb; ++x) {
      const double px = x + 0.5 - ax, py = y + 0.5 - ay;
      const double t = len2 > 0 ? std::clamp((px * dx + py * dy) / len2, 0.0, 1.0) : 0.0;
      const double ex = px - t * dx, ey = py - t * dy;
      if (ex * ex + ey * ey <= half * half) c.set(x, y, rgb);
    }
}

// The overlays' sizes grow with the image: glyph pixels of s x s, s = 1 up to 511 pixels.
int overlay_scale(const OverlayInputs& in) { return std::max(1, int(std::min(in.width, in.height) / 256)); }
int margin(int s) { return 4 * s; }

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

void draw_scale_bar(const Canvas& c, const OverlayInputs& in) {
  const auto bar = scale_bar_layout(in);
  if (!bar) return;
  const int s = overlay_scale(in);
  c.rect(bar->x0 + s, bar->y0 + s, bar->pixels, bar->thickness, kBlack);  // shadow
  c.rect(bar->x0, bar->y0, bar->pixels, bar->thickness, kWhite);
  const int w = text_width(bar->label, s);
  draw_text(c, bar->x0 + bar->pixels - w, bar->y0 - (kGlyphH + 3) * s, s, bar->label, kWhite);
}

void draw_axes(const Canvas& c, const OverlayInputs& in) {
  const Camera& cam = in.camera;
  const Vec3 forward = normalize(cam.at - cam.eye);
  const Vec3 right = normalize(cross(forward, normalize(cam.up)));  // as make_view_rays
  const Vec3 up = cross(right, forward);
  const int s = overlay_scale(in);
  const double radius = std::max(8.0, std::round(0.08 * std::min(in.width, in.height)));
  const double cx = margin(s) + 3 * s + radius, cy = double(in.height) - margin(s) - 3 * s - radius;
  constexpr std::array<double, 3> kColour[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  // The axis pointing farthest into the screen first, so the nearest is drawn over the others.
  std::array<int, 3> order{0, 1, 2};
  const Vec3 axis[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return dot(axis[a], forward) > dot(axis[b], forward); });
  for (int a : order) {
    // Image x along `right`, image rows down (against `up`).
    const double dx = dot(axis[a], right), dy = -dot(axis[a], up);
    draw_segment(c, cx, cy, cx + radius * dx, cy + radius * dy, 0.5 + 0.5 * s, kColour[a]);
    const std::string name(1, char('x' + a));
    const double lx = cx + (radius + 5 * s) * dx, ly = cy + (radius + 5 * s) * dy;
    draw_text(c, int(std::lround(lx - kGlyphW * s / 2.0)), int(std::lround(ly - kGlyphH * s / 2.0)), s, name, kColour[a]);
  }
}

void draw_color_bars(const Canvas& c, const OverlayInputs& in) {
  const int s = overlay_scale(in), m = margin(s);
  const int bw = 6 * s, bh = std::max(16, int(in.height) / 2);
  int right = int(in.width) - m;
  for (size_t i = in.bars.size(); i-- > 0;) {
    const ColorBar& bar = in.bars[i];
    const int top = m;
    for (int r = 0; r < bh; ++r) {
      // Row 0 at hi, the last row at lo (t exactly 1 and 0 there).
      const double t = bh > 1 ? 1.0 - double(r) / double(bh - 1) : 1.0;
      c.rect(right - bw, top + r, bw, 1, color_bar_rgb(bar, bar.lo + t * (bar.hi - bar.lo)));
    }
    const std::string hi = number_text(bar.hi), lo = number_text(bar.lo);
    const int lw = std::max(text_width(hi, s), text_width(lo, s));
    const int tx = right - bw - 3 * s;  // labels right-aligned left of the bar
    draw_text(c, tx - text_width(hi, s), top, s, hi, kWhite);
    draw_text(c, tx - text_width(lo, s), top + bh - kGlyphH * s, s, lo, kWhite);
    right = tx - lw - 4 * s;
  }
}

}  // namespace

LengthUnit length_unit_or_unknown(const std::string& t) {
  if (t == "nm" || t == "nanometer" || t == "nanometre") return LengthUnit::Nanometre;
  if (t == "um" || t == "\xC2\xB5m" || t == "\xCE\xBCm" || t == "micrometer" || t == "micrometre" || t == "micron")
    return LengthUnit::Micrometre;
  if (t == "mm" || t == "millimeter" || t == "millimetre") return LengthUnit::Millimetre;
  if (t == "cm" || t == "centimeter" || t == "centimetre") return LengthUnit::Centimetre;
  if (t == "m" || t == "meter" || t == "metre") return LengthUnit::Metre;
  return LengthUnit::Unknown;
}

LengthUnit parse_length_unit(const std::string& t, const std::string& what) {
  const LengthUnit u = length_unit_or_unknown(t);
  if (u == LengthUnit::Unknown && t != "units")
    throw Error(what + " must be nm, um (µm), mm, cm, m or units, not '" + t + "'");
  return u;
}

const char* length_unit_name(LengthUnit u) {
  switch (u) {
    case LengthUnit::Nanometre: return "nm";
    case LengthUnit::Micrometre: return "\xC2\xB5m";
    case LengthUnit::Millimetre: return "mm";
    case LengthUnit::Centimetre: return "cm";
    case LengthUnit::Metre: return "m";
    case LengthUnit::Unknown: break;
  }
  return "units";
}

double round_length_125(double v) {
  const double p = std::pow(10.0, std::floor(std::log10(v)));
  // log10 rounding can put v just below p (v = 1000 -> p = 1000 or 100): checked both ways.
  double best = p / 10;
  for (double base : {p / 10, p, p * 10})
    for (double f : {1.0, 2.0, 5.0})
      if (f * base <= v * (1 + 1e-12)) best = std::max(best, f * base);
  return best;
}

double world_per_pixel(const Camera& cam, unsigned height) {
  const double h = cam.ortho ? cam.ortho_height
                             : 2 * length(cam.at - cam.eye) * std::tan(0.5 * cam.fov_deg * std::numbers::pi / 180.0);
  return h / double(height);
}

std::optional<ScaleBarLayout> scale_bar_layout(const OverlayInputs& in) {
  const double p = world_per_pixel(in.camera, in.height);
  if (!(p > 0 && std::isfinite(p))) return std::nullopt;
  const int s = overlay_scale(in), m = margin(s);
  ScaleBarLayout b;
  // About a fifth of the width, rounded down to 1-2-5 (steps at most 2.5 apart): 2/25 to 1/5 of it.
  b.length = round_length_125(p * in.width / 5);
  b.pixels = int(std::lround(b.length / p));
  b.thickness = 3 * s;
  if (b.pixels < 1 || b.pixels > int(in.width) - 2 * m) return std::nullopt;
  b.x0 = int(in.width) - m - b.pixels;
  b.y0 = int(in.height) - m - s - b.thickness;  // room for the shadow below
  b.label = number_text(b.length) + " " + length_unit_name(in.unit);
  return b;
}

std::array<double, 3> color_bar_rgb(const ColorBar& bar, double v) {
  // The largest opacity over the bar: the table's points inside [lo, hi] and its ends (the table
  // is linear between points, so its maximum is at one of them).
  double amax = std::max(bar.tf.evaluate(bar.lo)[3], bar.tf.evaluate(bar.hi)[3]);
  for (const auto& p : bar.tf.points)
    if (p.value >= bar.lo && p.value <= bar.hi) amax = std::max(amax, p.rgba[3]);
  const auto c = bar.tf.evaluate(v);
  const double a = amax > 0 ? c[3] / amax : 0.0;
  return {std::clamp(c[0] * a, 0.0, 1.0), std::clamp(c[1] * a, 0.0, 1.0), std::clamp(c[2] * a, 0.0, 1.0)};
}

void draw_overlays(ImageRGBA& tile, unsigned x0, unsigned y0, const OverlayInputs& in) {
  if (!in.show.any() || in.width == 0 || in.height == 0) return;
  const Canvas c{tile, int(x0), int(y0)};
  if (in.show.colorbar) draw_color_bars(c, in);
  if (in.show.axes) draw_axes(c, in);
  if (in.show.scale_bar) draw_scale_bar(c, in);
}

}  // namespace sparsecast
