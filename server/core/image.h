// Images: the renderer's premultiplied float RGBA and 8-bit RGB for output, with PNG, PPM and JPEG
// (libjpeg-turbo's TurboJPEG) encoders and the comparisons the image tests use.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "status.h"
#include "transfer_function.h"
#include "vec.h"

namespace ra {

// Premultiplied RGBA, row-major, y down.
struct ImageRGBA {
  int width = 0, height = 0;
  std::vector<Rgba> pixels;
  void resize(int w, int h) { width = w; height = h; pixels.assign(size_t(w) * h, Rgba{0, 0, 0, 0}); }
  // Sizes the image for a renderer that writes every pixel: values left as they were.
  void reshape(int w, int h) { width = w; height = h; pixels.resize(size_t(w) * h); }
  Rgba& at(int x, int y) { return pixels[size_t(y) * width + x]; }
  const Rgba& at(int x, int y) const { return pixels[size_t(y) * width + x]; }
};

struct Image8 {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // 3 bytes per pixel
};

// A component in [0, 1] (clamped; NaN as 0) rounded to 8 bits: every 8-bit image here is made by
// it. Clamped by SSE's min and max, without branches: std::clamp compiled to two, which the
// volume's pixels among the background's mispredicted.
inline uint8_t to_8bit(float v) {
#if defined(__SSE__)
  v = _mm_cvtss_f32(_mm_min_ss(_mm_max_ss(_mm_set_ss(v), _mm_setzero_ps()), _mm_set_ss(1.f)));
#else
  v = v > 0 ? std::min(v, 1.f) : 0.f;
#endif
  return uint8_t(v * 255.f + 0.5f);
}

// Composites over an opaque background colour (components in [0, 1]) and rounds to 8 bits.
Image8 to_rgb8(const ImageRGBA& image, Vec3 background);

Status write_png(const std::string& path, const Image8& image);
Result<Image8> read_png(const std::string& path);
Status write_ppm(const std::string& path, const Image8& image);
Result<std::vector<uint8_t>> encode_jpeg(const Image8& image, int quality);
Result<std::vector<uint8_t>> encode_png(const Image8& image);
Result<Image8> decode_png(const std::vector<uint8_t>& bytes);
// Picks the format from the extension: .png, .ppm, .jpg/.jpeg.
Status write_image(const std::string& path, const Image8& image, int jpeg_quality = 90);

// Largest difference of any channel of any pixel (0..255); images must have equal sizes.
int max_channel_difference(const Image8& a, const Image8& b);
// Peak signal-to-noise ratio in dB over RGB; infinity for identical images.
double psnr(const Image8& a, const Image8& b);
// |a - b| per channel, amplified 8x, for looking at failures.
Image8 difference_image(const Image8& a, const Image8& b);

}  // namespace ra
