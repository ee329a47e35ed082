#include "dynamic_resolution.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <omp.h>

namespace ra {

namespace {
// The band of pixel column (or row) x of n: the bands are concentric squares, so a pixel's is the
// larger of its column's and its row's.
inline int band(int x, int n) {
  const float d = std::abs((float(x) + 0.5f) / float(n) * 2 - 1);
  return d < 0.5f ? 0 : (d < 0.75f ? 1 : 2);
}
inline int stride_shift(int band, int level) { return std::clamp(band + level - 2, 0, 2); }
}  // namespace

int resolution_stride(int x, int y, int width, int height, int level) {
  if (level <= 0) return 1;
  return 1 << stride_shift(std::max(band(x, width), band(y, height)), level);
}

double ray_share(int level) {
  constexpr double area[3] = {0.25, 0.3125, 0.4375};
  double share = 0;
  for (int band = 0; band < 3; ++band) {
    const int stride = 1 << std::clamp(band + level - 2, 0, 2);
    share += area[band] / (stride * stride);
  }
  return share;
}

namespace {
// The lattice points around pixel coordinate x at stride s: x0 <= x <= x1.
inline void lattice(int x, int s, int n, int& x0, int& x1) {
  x0 = x / s * s;
  x1 = std::min(x0 + s, n - 1);
}
}  // namespace

void build_ray_mask(int width, int height, int level, std::vector<uint8_t>& cast) {
  cast.assign(size_t(width) * height, level <= 0 ? 1 : 0);
  if (level <= 0) return;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      int s = resolution_stride(x, y, width, height, level);
      int x0, x1, y0, y1;
      lattice(x, s, width, x0, x1);
      lattice(y, s, height, y0, y1);
      cast[size_t(y0) * width + x0] = cast[size_t(y0) * width + x1] = 1;
      cast[size_t(y1) * width + x0] = cast[size_t(y1) * width + x1] = 1;
    }
}

void upsample(ImageRGBA& image, int level, const std::vector<uint8_t>& cast, int ox, int oy,
              int frame_width, int frame_height, int threads) {
  if (level <= 0) return;
  const int w = frame_width > 0 ? frame_width : image.width;
  const int h = frame_height > 0 ? frame_height : image.height;
  const int iw = image.width, ih = image.height;
  // A pixel's stride follows from its column's band and its row's; along each axis, per stride,
  // the lattice points around each column (or row) and the fraction of the way between them, as
  // float(x - x0) / float(x1 - x0): per pixel only lookups, and the same bits.
  struct Lattice {
    int lo = -1, hi = -1;  // -1: a point outside the rectangle
    float f = 0;
  };
  auto lattices = [&](int origin, int n, int frame) {
    std::vector<std::array<Lattice, 3>> out(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i)
      for (int shift = 0; shift < 3; ++shift) {
        const int x = origin + i, x0 = x >> shift << shift, x1 = std::min(x0 + (1 << shift), frame - 1);
        if (x0 < origin || x1 >= origin + n) continue;
        out[size_t(i)][size_t(shift)] = {x0 - origin, x1 - origin,
                                         x1 > x0 ? float(x - x0) / float(x1 - x0) : 0};
      }
    return out;
  };
  const auto columns = lattices(ox, iw, w), rows = lattices(oy, ih, h);
  std::vector<uint8_t> band_x(static_cast<size_t>(iw));
  for (int x = 0; x < iw; ++x) band_x[size_t(x)] = uint8_t(band(ox + x, w));
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : omp_get_max_threads())
  for (int y = 0; y < ih; ++y) {
    const uint8_t* ray = &cast[size_t(oy + y) * w + ox];
    const int band_y = band(oy + y, h);
    Rgba* out = &image.at(0, y);
    for (int x = 0; x < iw; ++x) {
      if (ray[x]) continue;
      const int shift = stride_shift(std::max(int(band_x[size_t(x)]), band_y), level);
      const Lattice& cx = columns[size_t(x)][size_t(shift)];
      const Lattice& cy = rows[size_t(y)][size_t(shift)];
      if (cx.lo < 0 || cy.lo < 0) continue;  // its lattice points are not all in the rectangle
      const float fx = cx.f, fy = cy.f;
      const Rgba &a = image.at(cx.lo, cy.lo), &b = image.at(cx.hi, cy.lo),
                 &c = image.at(cx.lo, cy.hi), &d = image.at(cx.hi, cy.hi);
      auto mix = [&](float pa, float pb, float pc, float pd) {
        return (1 - fy) * ((1 - fx) * pa + fx * pb) + fy * ((1 - fx) * pc + fx * pd);
      };
      out[x] = {mix(a.r, b.r, c.r, d.r), mix(a.g, b.g, c.g, d.g), mix(a.b, b.b, c.b, d.b),
                mix(a.a, b.a, c.a, d.a)};
    }
  }
}

}  // namespace ra
