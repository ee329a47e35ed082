#include "dynamic_resolution.h"

#include <gtest/gtest.h>

#include <algorithm>

namespace ra {
namespace {

TEST(DynamicResolution, LevelZeroCastsEveryRay) {
  std::vector<uint8_t> cast;
  build_ray_mask(40, 30, 0, cast);
  EXPECT_EQ(std::count(cast.begin(), cast.end(), 1), 40 * 30);
}

TEST(DynamicResolution, CentreKeepsFullDensityAndOuterBandsThin) {
  const int w = 400, h = 300;
  EXPECT_EQ(resolution_stride(200, 150, w, h, 2), 1);
  EXPECT_EQ(resolution_stride(200, 60, w, h, 2), 2);   // middle band
  EXPECT_EQ(resolution_stride(5, 5, w, h, 2), 4);      // outer band
  EXPECT_EQ(resolution_stride(5, 5, w, h, 1), 2);
  EXPECT_EQ(resolution_stride(200, 150, w, h, 3), 2);
  std::vector<uint8_t> cast;
  int64_t previous = int64_t(w) * h + 1;
  for (int level = 0; level <= kMaxResolutionLevel; ++level) {
    build_ray_mask(w, h, level, cast);
    int64_t n = std::count(cast.begin(), cast.end(), 1);
    EXPECT_LT(n, previous) << "level " << level;
    previous = n;
  }
  // Level 2 casts well under half the rays of full resolution (Fig. 2.7's purpose).
  build_ray_mask(w, h, 2, cast);
  EXPECT_LT(std::count(cast.begin(), cast.end(), 1), w * h / 2);
}

TEST(DynamicResolution, UpsamplingIsExactForLinearImages) {
  const int w = 61, h = 47;
  for (int level = 1; level <= kMaxResolutionLevel; ++level) {
    std::vector<uint8_t> cast;
    build_ray_mask(w, h, level, cast);
    ImageRGBA im;
    im.resize(w, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (cast[size_t(y) * w + x]) im.at(x, y) = {float(x) / w, float(y) / h, 0.5f, 1};
    upsample(im, level, cast);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        ASSERT_NEAR(im.at(x, y).r, float(x) / w, 1e-5) << x << "," << y << " level " << level;
        ASSERT_NEAR(im.at(x, y).g, float(y) / h, 1e-5);
        ASSERT_NEAR(im.at(x, y).a, 1, 1e-5);
      }
  }
}

// ray_share is what the gateway's ladder predicts with: it must be the mask's share of pixels.
TEST(DynamicResolution, RayShareIsTheMasksShareOfPixels) {
  std::vector<uint8_t> cast;
  for (int level = 0; level <= kMaxResolutionLevel; ++level) {
    build_ray_mask(1600, 1200, level, cast);
    double cast_share = double(std::count(cast.begin(), cast.end(), 1)) / double(cast.size());
    EXPECT_NEAR(ray_share(level), cast_share, 0.005) << "level " << level;
  }
}

}  // namespace
}  // namespace ra
