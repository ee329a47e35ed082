#include "dynamic_resolution.h"

#include <algorithm>
#include <cmath>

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
              int frame_width, int frame_height) {
  if (level <= 0) return;
  const int w = frame_width > 0 ? frame_width : image.width;
  const int h = frame_height > 0 ? frame_height : image.height;
  const int iw = image.width, ih = image.height;
  // Per pixel only lookups: the bands of the columns and rows, and the fractions k / d of the
  // way between lattice points d apart, each as float(k) / float(d) (the same bits).
  std::vector<uint8_t> band_x(static_cast<size_t>(iw)), band_y(static_cast<size_t>(ih));
  for (int x = 0; x < iw; ++x) band_x[size_t(x)] = uint8_t(band(ox + x, w));
  for (int y = 0; y < ih; ++y) band_y[size_t(y)] = uint8_t(band(oy + y, h));
  float frac[kMaxStride + 1][kMaxStride + 1] = {};
  for (int d = 1; d <= kMaxStride; ++d)
    for (int k = 0; k <= d; ++k) frac[d][k] = float(k) / float(d);
#pragma omp parallel for schedule(static)
  for (int y = oy; y < oy + ih; ++y) {
    const uint8_t* ray = &cast[size_t(y) * w];
    for (int x = ox; x < ox + iw; ++x) {
      if (ray[x]) continue;
      const int shift = stride_shift(std::max(band_x[size_t(x - ox)], band_y[size_t(y - oy)]), level);
      const int x0 = x >> shift << shift, x1 = std::min(x0 + (1 << shift), w - 1);
      const int y0 = y >> shift << shift, y1 = std::min(y0 + (1 << shift), h - 1);
      if (x0 < ox || y0 < oy || x1 >= ox + iw || y1 >= oy + ih) continue;
      const float fx = frac[x1 - x0][x - x0], fy = frac[y1 - y0][y - y0];
      const Rgba &a = image.at(x0 - ox, y0 - oy), &b = image.at(x1 - ox, y0 - oy),
                 &c = image.at(x0 - ox, y1 - oy), &d = image.at(x1 - ox, y1 - oy);
      auto mix = [&](float pa, float pb, float pc, float pd) {
        return (1 - fy) * ((1 - fx) * pa + fx * pb) + fy * ((1 - fx) * pc + fx * pd);
      };
      image.at(x - ox, y - oy) = {mix(a.r, b.r, c.r, d.r), mix(a.g, b.g, c.g, d.g),
                                  mix(a.b, b.b, c.b, d.b), mix(a.a, b.a, c.a, d.a)};
    }
  }
}

}  // namespace ra
