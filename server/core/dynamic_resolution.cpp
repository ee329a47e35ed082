#include "dynamic_resolution.h"

#include <algorithm>
#include <cmath>

namespace ra {

int resolution_stride(int x, int y, int width, int height, int level) {
  if (level <= 0) return 1;
  float u = std::abs((float(x) + 0.5f) / float(width) * 2 - 1);
  float v = std::abs((float(y) + 0.5f) / float(height) * 2 - 1);
  float d = std::max(u, v);
  int band = d < 0.5f ? 0 : (d < 0.75f ? 1 : 2);
  return 1 << std::clamp(band + level - 2, 0, 2);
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
#pragma omp parallel for schedule(static)
  for (int y = oy; y < oy + ih; ++y)
    for (int x = ox; x < ox + iw; ++x) {
      if (cast[size_t(y) * w + x]) continue;
      int s = resolution_stride(x, y, w, h, level);
      int x0, x1, y0, y1;
      lattice(x, s, w, x0, x1);
      lattice(y, s, h, y0, y1);
      if (x0 < ox || y0 < oy || x1 >= ox + iw || y1 >= oy + ih) continue;
      float fx = x1 > x0 ? float(x - x0) / float(x1 - x0) : 0;
      float fy = y1 > y0 ? float(y - y0) / float(y1 - y0) : 0;
      const Rgba &a = image.at(x0 - ox, y0 - oy), &b = image.at(x1 - ox, y0 - oy),
                 &c = image.at(x0 - ox, y1 - oy), &d = image.at(x1 - ox, y1 - oy);
      auto mix = [&](float pa, float pb, float pc, float pd) {
        return (1 - fy) * ((1 - fx) * pa + fx * pb) + fy * ((1 - fx) * pc + fx * pd);
      };
      image.at(x - ox, y - oy) = {mix(a.r, b.r, c.r, d.r), mix(a.g, b.g, c.g, d.g), mix(a.b, b.b, c.b, d.b),
                        mix(a.a, b.a, c.a, d.a)};
    }
}

}  // namespace ra
