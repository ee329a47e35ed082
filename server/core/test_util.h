// Helpers shared by the core's tests.
#pragma once

#include <filesystem>
#include <string>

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

inline Image8 render8(const BrickedVolume& v, const Camera& c, const TransferFunction& tf,
                      const RenderSettings& s, FrameStats* stats = nullptr) {
  Renderer r(v);
  ImageRGBA img;
  auto st = r.render(c, tf, s, img);
  RA_CHECK(st.ok());
  if (stats) *stats = *st;
  return to_rgb8(img, {0, 0, 0});
}

inline std::string output_dir() {
  std::string d = std::string(RENDASUNDER_SOURCE_DIR) + "/build/test-output";
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace ra::test
