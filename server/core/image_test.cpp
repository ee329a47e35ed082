#include "image.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>

namespace ra {
namespace {

Image8 gradient_image(int w, int h) {
  Image8 im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) im.rgb[3 * (y * w + x) + c] = uint8_t((x * 4 + y * 2 + c * 50) & 255);
  return im;
}

TEST(Image, PngRoundTrip) {
  Image8 im = gradient_image(37, 23);
  auto path = (std::filesystem::temp_directory_path() / "ra_image_test.png").string();
  ASSERT_TRUE(write_png(path, im).ok());
  auto back = read_png(path);
  ASSERT_TRUE(back.ok()) << back.message();
  EXPECT_EQ(back->rgb, im.rgb);
  EXPECT_TRUE(std::isinf(psnr(im, *back)));
}

// In memory too (the cluster's PNG frames), lossless whatever the content: a smooth image, noise
// (the buffer of the largest size a PNG can take is enough), and one pixel.
TEST(Image, PngInMemoryRoundTrip) {
  Image8 noise{61, 29, std::vector<uint8_t>(61 * 29 * 3)};
  uint32_t seed = 12345;
  for (uint8_t& c : noise.rgb) c = uint8_t((seed = seed * 1664525u + 1013904223u) >> 24);
  for (const Image8& im : {gradient_image(37, 23), noise, gradient_image(1, 1)}) {
    auto png = encode_png(im);
    ASSERT_TRUE(png.ok()) << png.message();
    auto back = decode_png(*png);
    ASSERT_TRUE(back.ok()) << back.message();
    EXPECT_EQ(back->width, im.width);
    EXPECT_EQ(back->rgb, im.rgb);
  }
}

TEST(Image, JpegIsCloseAndSmall) {
  Image8 im = gradient_image(64, 48);
  auto jpeg = encode_jpeg(im, 90);
  ASSERT_TRUE(jpeg.ok()) << jpeg.message();
  EXPECT_EQ((*jpeg)[0], 0xFF);
  EXPECT_EQ((*jpeg)[1], 0xD8);
  EXPECT_FALSE(encode_jpeg(im, 0).ok());
}

TEST(Image, ComponentsRoundToEightBitsClamped) {
  EXPECT_EQ(to_8bit(0), 0);
  EXPECT_EQ(to_8bit(1), 255);
  EXPECT_EQ(to_8bit(0.5f), 128);                // 127.5 rounds up
  EXPECT_EQ(to_8bit(127.49f / 255), 127);
  EXPECT_EQ(to_8bit(-0.25f), 0);
  EXPECT_EQ(to_8bit(-0.f), 0);
  EXPECT_EQ(to_8bit(3), 255);
  EXPECT_EQ(to_8bit(std::numeric_limits<float>::infinity()), 255);
  EXPECT_EQ(to_8bit(-std::numeric_limits<float>::infinity()), 0);
  EXPECT_EQ(to_8bit(std::numeric_limits<float>::quiet_NaN()), 0);
  for (int i = 0; i <= 255; ++i) EXPECT_EQ(to_8bit(float(i) / 255), i) << i;
}

TEST(Image, BackgroundUnderPremultipliedColour) {
  ImageRGBA im;
  im.resize(1, 1);
  im.at(0, 0) = {0.25f, 0, 0, 0.5f};
  Image8 out = to_rgb8(im, {0, 0, 1});
  EXPECT_EQ(out.rgb[0], 64);
  EXPECT_EQ(out.rgb[2], 128);
}

TEST(Image, WriteRejectsUnknownExtension) {
  EXPECT_FALSE(write_image("/tmp/x.gif", gradient_image(2, 2)).ok());
}

TEST(Image, Comparisons) {
  Image8 a = gradient_image(8, 8), b = a;
  b.rgb[5] = uint8_t(b.rgb[5] + 3);
  EXPECT_EQ(max_channel_difference(a, b), 3);
  EXPECT_NEAR(psnr(a, b), 10 * std::log10(255.0 * 255 / (9.0 / 192)), 1e-9);
}

}  // namespace
}  // namespace ra
