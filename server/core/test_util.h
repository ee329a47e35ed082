// Helpers shared by the core's tests.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "renderer.h"

namespace ra::test {

// The real CT head: ../shared/data when present (CI and developers), else the dataset that
// scripts/fetch_dataset.py fetched into data/ (a user's clone). Empty if neither is there.
inline std::string ct_head_meta() {
  for (const char* dir : {"/../shared/data", "/data"}) {
    std::string p = std::string(RENDASUNDER_SOURCE_DIR) + dir + "/invesalius_cranium_ct/meta.json";
    if (std::filesystem::exists(p)) return p;
  }
  return "";
}

// A volume's voxels in a raw file of the temporary directory, for volumes opened from files
// (their bricks read on demand).
inline std::string write_raw(const Volume& v, const std::string& name) {
  auto p = std::filesystem::temp_directory_path() / ("ra_test_" + name + ".raw");
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(v.bytes.data()), std::streamsize(v.bytes.size()));
  return p.string();
}

inline Image8 render8(const BrickedVolume& v, const Camera& c, const TransferFunction& tf,
                      const RenderSettings& s, FrameStats* stats = nullptr) {
  Renderer r(v);
  ImageRGBA img;
  auto st = r.render(c, tf, s, img);
  RA_CHECK(st.ok());
  if (stats) *stats = *st;
  return to_rgb8(img, {0, 0, 0});
}

// Random cameras around, inside, on brick boundaries of and looking out of a 64^3 volume.
inline std::vector<Camera> random_cameras(int n) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0, 1);
  auto dir = [&] {
    Vec3 d;
    do d = {2 * u(rng) - 1, 2 * u(rng) - 1, 2 * u(rng) - 1};
    while (length(d) < 0.1f || length(d) > 1);
    return normalize(d);
  };
  const Vec3 centre{31.5f, 31.5f, 31.5f};
  std::vector<Camera> cams;
  for (int i = 0; i < n; ++i) {
    Camera c;
    int kind = i % 5;
    if (kind == 0 || kind == 1) {  // outside, looking in
      c.eye = centre + dir() * (60 + 60 * u(rng));
      c.center = centre + dir() * (8 * u(rng));
    } else if (kind == 2) {  // inside, any direction
      c.eye = {63 * u(rng), 63 * u(rng), 63 * u(rng)};
      c.center = c.eye + dir();
    } else if (kind == 3) {  // inside, exactly on brick planes, looking back out at a corner
      c.eye = {32, 16, 8 + 24 * u(rng)};
      c.center = c.eye + normalize(c.eye - centre) + dir() * 0.3f;
    } else {  // orthographic through the volume, sometimes axis-aligned
      c.eye = centre + (i % 2 ? Vec3{0, 0, 80} : dir() * 80);
      c.center = centre;
      c.ortho_height = 50 + 40 * u(rng);
    }
    c.up = dir();
    c.fov_deg = 25 + 50 * u(rng);
    if (validate(c).ok()) cams.push_back(c);
    else --i;
  }
  return cams;
}

// A small frame for the agreement tests: 72x56, early termination at full opacity, 2 threads,
// tiles of 8.
constexpr Partition kPartitions[] = {Partition::image_tiled, Partition::object_blocked,
                                     Partition::bisection};

// The picture of `s` by every partition, with packets and with the scalar kernel, each within
// 1/255 of the first, which is returned.
inline Image8 agreed(const BrickedVolume& b, const Camera& c, const TransferFunction& tf,
                     RenderSettings s) {
  Image8 first;
  for (Partition p : kPartitions)
    for (bool packets : {true, false}) {
      s.partition = p;
      s.packets = packets;
      Image8 im = render8(b, c, tf, s);
      if (first.rgb.empty()) first = im;
      EXPECT_LE(max_channel_difference(first, im), 1)
          << partition_name(p) << (packets ? " packets" : " scalar") << (s.shading ? ", shaded" : "");
    }
  return first;
}

inline RenderSettings small_frame() {
  RenderSettings s;
  s.width = 72;
  s.height = 56;
  s.ert = 1;
  s.threads = 2;
  s.tile_size = 8;
  return s;
}

inline std::string output_dir() {
  std::string d = std::string(RENDASUNDER_SOURCE_DIR) + "/build/test-output";
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace ra::test
