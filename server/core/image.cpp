#include "image.h"

#include <png.h>
#include <turbojpeg.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

namespace ra {

Image8 to_rgb8(const ImageRGBA& image, Vec3 bg) {
  Image8 out{image.width, image.height, std::vector<uint8_t>(size_t(image.width) * image.height * 3)};
  for (size_t i = 0; i < image.pixels.size(); ++i) {
    const Rgba& p = image.pixels[i];
    float t = 1 - p.a;
    out.rgb[3 * i + 0] = to_8bit(p.r + t * bg.x);
    out.rgb[3 * i + 1] = to_8bit(p.g + t * bg.y);
    out.rgb[3 * i + 2] = to_8bit(p.b + t * bg.z);
  }
  return out;
}

namespace {
struct FileCloser {
  void operator()(FILE* f) const { if (f) std::fclose(f); }
};
using File = std::unique_ptr<FILE, FileCloser>;
}  // namespace

Status write_png(const std::string& path, const Image8& image) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  png.width = png_uint_32(image.width);
  png.height = png_uint_32(image.height);
  png.format = PNG_FORMAT_RGB;
  if (!png_image_write_to_file(&png, path.c_str(), 0, image.rgb.data(), 0, nullptr))
    return Status::error("cannot write PNG '" + path + "': " + png.message);
  return {};
}

Result<Image8> read_png(const std::string& path) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, path.c_str()))
    return Status::error("cannot read PNG '" + path + "': " + png.message);
  png.format = PNG_FORMAT_RGB;
  Image8 out{int(png.width), int(png.height), std::vector<uint8_t>(PNG_IMAGE_SIZE(png))};
  if (!png_image_finish_read(&png, nullptr, out.rgb.data(), 0, nullptr))
    return Status::error("cannot decode PNG '" + path + "': " + png.message);
  return out;
}

Result<std::vector<uint8_t>> encode_png(const Image8& image) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  png.width = png_uint_32(image.width);
  png.height = png_uint_32(image.height);
  png.format = PNG_FORMAT_RGB;
  // Speed over size (about 2x the bytes of the default), and one pass into a buffer of the
  // largest size it can take: asked for the size first, libpng compresses the image twice.
  // A still 800x600 frame took 125 ms to encode, more than to render.
  png.flags = PNG_IMAGE_FLAG_FAST;
  png_alloc_size_t size = PNG_IMAGE_PNG_SIZE_MAX(png);
  std::vector<uint8_t> out(size);
  if (!png_image_write_to_memory(&png, out.data(), &size, 0, image.rgb.data(), 0, nullptr))
    return Status::error(std::string("PNG encoding failed: ") + png.message);
  out.resize(size);
  return out;
}

Result<Image8> decode_png(const std::vector<uint8_t>& bytes) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&png, bytes.data(), bytes.size()))
    return Status::error(std::string("cannot read PNG: ") + png.message);
  png.format = PNG_FORMAT_RGB;
  Image8 out{int(png.width), int(png.height), std::vector<uint8_t>(PNG_IMAGE_SIZE(png))};
  if (!png_image_finish_read(&png, nullptr, out.rgb.data(), 0, nullptr))
    return Status::error(std::string("cannot decode PNG: ") + png.message);
  return out;
}

Status write_ppm(const std::string& path, const Image8& image) {
  File f(std::fopen(path.c_str(), "wb"));
  if (!f) return Status::error("cannot write PPM '" + path + "'");
  std::fprintf(f.get(), "P6\n%d %d\n255\n", image.width, image.height);
  if (std::fwrite(image.rgb.data(), 1, image.rgb.size(), f.get()) != image.rgb.size())
    return Status::error("short write to PPM '" + path + "'");
  return {};
}

Result<std::vector<uint8_t>> encode_jpeg(const Image8& image, int quality) {
  if (quality < 1 || quality > 100) return Status::error("JPEG quality must be between 1 and 100");
  std::unique_ptr<void, int (*)(tjhandle)> tj(tjInitCompress(), tjDestroy);
  if (!tj) return Status::error("cannot start the JPEG encoder");
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  int rc = tjCompress2(tj.get(), image.rgb.data(), image.width, 0, image.height, TJPF_RGB, &buffer,
                       &size, TJSAMP_420, quality, TJFLAG_FASTDCT);
  if (rc != 0) {
    std::string why = tjGetErrorStr2(tj.get());
    tjFree(buffer);
    return Status::error("JPEG encoding failed: " + why);
  }
  std::vector<uint8_t> out(buffer, buffer + size);
  tjFree(buffer);
  return out;
}

Status write_image(const std::string& path, const Image8& image, int jpeg_quality) {
  auto ends_with = [&](const char* ext) {
    std::string e(ext);
    if (path.size() < e.size()) return false;
    return std::equal(e.rbegin(), e.rend(), path.rbegin(),
                      [](char a, char b) { return a == std::tolower(static_cast<unsigned char>(b)); });
  };
  if (ends_with(".png")) return write_png(path, image);
  if (ends_with(".ppm")) return write_ppm(path, image);
  if (ends_with(".jpg") || ends_with(".jpeg")) {
    auto jpeg = encode_jpeg(image, jpeg_quality);
    if (!jpeg.ok()) return jpeg.status();
    File f(std::fopen(path.c_str(), "wb"));
    if (!f) return Status::error("cannot write JPEG '" + path + "'");
    if (std::fwrite(jpeg->data(), 1, jpeg->size(), f.get()) != jpeg->size())
      return Status::error("short write to JPEG '" + path + "'");
    return {};
  }
  return Status::error("output '" + path + "' must end in .png, .ppm or .jpg");
}

int max_channel_difference(const Image8& a, const Image8& b) {
  RA_CHECK(a.width == b.width && a.height == b.height);
  int m = 0;
  for (size_t i = 0; i < a.rgb.size(); ++i) m = std::max(m, std::abs(int(a.rgb[i]) - int(b.rgb[i])));
  return m;
}

double psnr(const Image8& a, const Image8& b) {
  RA_CHECK(a.width == b.width && a.height == b.height);
  double se = 0;
  for (size_t i = 0; i < a.rgb.size(); ++i) {
    double d = double(a.rgb[i]) - double(b.rgb[i]);
    se += d * d;
  }
  if (se == 0) return std::numeric_limits<double>::infinity();
  double mse = se / double(a.rgb.size());
  return 10 * std::log10(255.0 * 255.0 / mse);
}

Image8 difference_image(const Image8& a, const Image8& b) {
  RA_CHECK(a.width == b.width && a.height == b.height);
  Image8 d{a.width, a.height, std::vector<uint8_t>(a.rgb.size())};
  for (size_t i = 0; i < a.rgb.size(); ++i)
    d.rgb[i] = uint8_t(std::min(255, 8 * std::abs(int(a.rgb[i]) - int(b.rgb[i]))));
  return d;
}

}  // namespace ra
