// Gradient opacity and the clip box: analytic pictures, every partition and both kernels.
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>

#include "renderer.h"
#include "test_util.h"

namespace ra {
namespace {

using test::agreed;
using test::kPartitions;

constexpr float kAlpha = 0.05f;

// White, opacity kAlpha per unit length from value 100 up, clear below.
TransferFunction step_tf() {
  TransferFunction tf;
  tf.opacity = {{0, 0}, {99, 0}, {100, kAlpha}, {255, kAlpha}};
  tf.color = {{0, 1, 1, 1}, {255, 1, 1, 1}};
  tf.unit_distance = 1;
  return tf;
}

// 33^3 voxels, world = voxel units; `inside(x, y, z)` voxels hold 200, the rest 0.
template <class F>
Volume volume_of(F inside) {
  Volume v;
  v.dims = {33, 33, 33};
  v.bytes.resize(33 * 33 * 33);
  for (int z = 0; z < 33; ++z)
    for (int y = 0; y < 33; ++y)
      for (int x = 0; x < 33; ++x)
        v.bytes[size_t(x + 33 * (y + 33 * z))] = inside(x, y, z) ? 200 : 0;
  return v;
}

// Orthographic, head-on along -z, 40x40 pixels over 40 world units: pixel (px, py) looks along
// world x = px - 3.5, y = 35.5 - py through the whole depth z = 0..32.
Camera head_on() {
  Camera c;
  c.eye = {16, 16, 42};
  c.center = {16, 16, 0};
  c.ortho_height = 40;
  return c;
}

RenderSettings settings(Partition p, bool packets) {
  RenderSettings s;
  s.width = s.height = 40;
  s.ert = 1;
  s.partition = p;
  s.packets = packets;
  s.threads = 2;
  return s;
}

float depth_opacity(float length, float alpha = kAlpha) { return 1 - std::pow(1 - alpha, length); }

// A slab x in [8, 24] seen edge-on: without gradient opacity its interior is opaque; with a curve
// that keeps only steep gradients, the interior (no gradient) vanishes and the faces stay. At
// x = 7.5 the value is 100 and the gradient 100 per unit length (factor 1); at x = 8.5 the value
// is 200 and the gradient 50 (factor 0.9); in the interior the gradient is 0 (factor 0).
TEST(GradientOpacity, ASlabsFacesAppearAndItsInteriorVanishes) {
  Volume v = volume_of([](int x, int, int) { return x >= 8 && x <= 24; });
  TransferFunction plain = step_tf(), faces = step_tf();
  faces.gradient_opacity = {{0, 0}, {41, 0}, {51, 1}};
  const float full = depth_opacity(32);
  for (int edge : {0, 8, 5})
    for (Partition p : kPartitions)
      for (bool packets : {true, false})
        for (bool shading : {false, true}) {
          BrickedVolume b(v, edge);
          RenderSettings s = settings(p, packets);
          s.shading = shading;
          const std::string what = "edge " + std::to_string(edge) + " " + partition_name(p) +
                                   (packets ? " packets" : " scalar") + (shading ? " shaded" : "");
          Renderer r(b);
          ImageRGBA a, g;
          ASSERT_TRUE(r.render(head_on(), plain, s, a).ok());
          ASSERT_TRUE(r.render(head_on(), faces, s, g).ok());
          for (int py = 8; py <= 32; ++py) {
            ASSERT_NEAR(a.at(20, py).a, full, 1e-3) << what;  // x = 16.5: interior
            ASSERT_EQ(g.at(20, py).a, 0) << what;
            ASSERT_NEAR(g.at(11, py).a, full, 1e-3) << what;  // x = 7.5: the face
            ASSERT_NEAR(g.at(28, py).a, full, 1e-3) << what;  // x = 24.5: the other face
            ASSERT_NEAR(g.at(12, py).a, depth_opacity(32, 0.9f * kAlpha), 1e-3) << what;
            ASSERT_EQ(g.at(32, py).a, 0) << what;             // x = 28.5: no material
          }
        }
}

// Gradient opacity on blobs: the partitions and the two kernels agree within 1/255.
TEST(GradientOpacity, PartitionsAndKernelsAgree) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  auto tf = transfer_function_preset("viridis", 255);
  ASSERT_TRUE(tf.ok());
  tf->opacity = {{0, 0}, {30, 0}, {160, 0.3f}, {255, 0.6f}};
  tf->gradient_opacity = {{0, 0.05f}, {5, 0.2f}, {20, 1}};
  BrickedVolume b(*v, 16);
  int64_t lit = 0;
  for (const Camera& c : test::random_cameras(8))
    for (bool shading : {false, true}) {
      RenderSettings s = test::small_frame();
      s.shading = shading;
      for (uint8_t x : agreed(b, c, *tf, s).rgb) lit += x > 0;
    }
  EXPECT_GT(lit, 8 * 72 * 56);  // the pictures are not empty
  // And the curve changes the picture.
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 2);
  RenderSettings s;
  s.width = 72;
  s.height = 56;
  TransferFunction none = *tf;
  none.gradient_opacity.clear();
  EXPECT_GT(max_channel_difference(test::render8(b, c, *tf, s), test::render8(b, c, none, s)), 20);
}

// A full cube cut to a box: inside the box's footprint each ray crosses the box's depth, outside
// it nothing; with a clip plane as well, the two cut together.
TEST(ClipBox, CutsACubeToTheBox) {
  Volume v = volume_of([](int, int, int) { return true; });
  ClipBox box{true, {4, 6, 9}, {20, 26, 23}};  // depth 14
  for (int edge : {0, 8, 5})
    for (Partition p : kPartitions)
      for (bool packets : {true, false})
        for (float step : {1.f, 0.5f}) {
          BrickedVolume b(v, edge);
          Renderer r(b);
          RenderSettings s = settings(p, packets);
          s.step = step;
          s.clip_box = box;
          const std::string what = "edge " + std::to_string(edge) + " " + partition_name(p) +
                                   (packets ? " packets" : " scalar") + " step " +
                                   std::to_string(step);
          ImageRGBA img;
          auto stats = r.render(head_on(), step_tf(), s, img);
          ASSERT_TRUE(stats.ok());
          for (int py = 0; py < 40; ++py)
            for (int px = 0; px < 40; ++px) {
              const float x = float(px) - 3.5f, y = 35.5f - float(py);
              const bool in = x > 4 && x < 20 && y > 6 && y < 26;
              ASSERT_NEAR(img.at(px, py).a, in ? depth_opacity(14) : 0.f, 1e-3)
                  << what << " at world " << x << ", " << y;
            }
          if (edge == 8) {
            // 4x4x4 bricks of 8 cells: x keeps 3 columns, y 4, z 2 (9..23): 24 of 64 render.
            EXPECT_EQ(stats->bricks_clipped, 40) << what;
            EXPECT_EQ(stats->bricks_rendered, 24) << what;
          }
          s.clip = {{0, 0, 1}, 16};  // keeps z <= 16: the box's z 9..16
          ASSERT_TRUE(r.render(head_on(), step_tf(), s, img).ok());
          ASSERT_NEAR(img.at(12, 20).a, depth_opacity(7), 1e-3) << what;
          ASSERT_EQ(img.at(2, 20).a, 0) << what;
        }
}

// Bricks outside the box are left out of the frame's work: they have no footprint (a cluster
// gives them to no one), and projecting the rest alone gives the whole picture.
TEST(ClipBox, BricksOutsideAreNotTouched) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  auto tf = transfer_function_preset("grayscale", 255);
  ASSERT_TRUE(tf.ok());
  BrickedVolume b(*v, 16);
  RenderSettings s;
  s.width = 64;
  s.height = 48;
  s.clip_box = {true, {0, 0, 0}, {31.5f, 63, 63}};  // half the volume: x <= 31.5
  s.skip_empty = false;  // every brick inside has a footprint
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 2);
  Renderer r(b);
  auto fp = r.footprints(c, *tf, s);
  ASSERT_TRUE(fp.ok());
  std::vector<int> kept;
  for (const Brick& brick : b.bricks()) {
    const bool outside = b.brick_lo_world(brick).x > 31.6f;
    EXPECT_EQ(fp->rect[brick.id].empty(), outside) << "brick " << brick.id;
    if (!outside) kept.push_back(brick.id);
  }
  EXPECT_EQ(kept.size(), b.bricks().size() / 2);
  ImageRGBA whole;
  auto stats = r.render(c, *tf, s, whole);
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->bricks_clipped, int(b.bricks().size() / 2));
  std::vector<BrickTile> tiles;
  ASSERT_TRUE(r.project(c, *tf, s, kept, tiles).ok());
  std::vector<const BrickTile*> order;
  for (int id : fp->front_to_back)
    for (const BrickTile& t : tiles)
      if (t.brick == id) order.push_back(&t);
  ImageRGBA parts;
  parts.resize(s.width, s.height);
  composite_tiles(order, {0, 0, s.width, s.height}, s.mode, parts);
  EXPECT_EQ(max_channel_difference(to_rgb8(whole, {0, 0, 0}), to_rgb8(parts, {0, 0, 0})), 0);
}

// Clip boxes on blobs: the partitions and the two kernels agree within 1/255.
TEST(ClipBox, PartitionsAndKernelsAgree) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  auto tf = transfer_function_preset("viridis", 255);
  ASSERT_TRUE(tf.ok());
  tf->opacity = {{0, 0}, {30, 0}, {160, 0.15f}, {255, 0.4f}};
  BrickedVolume b(*v, 16);
  for (const Camera& c : test::random_cameras(8)) {
    RenderSettings s = test::small_frame();
    s.clip_box = {true, {10.3f, 5, 20}, {50, 47.7f, 60.2f}};
    s.clip = {{1, 1, 0}, 70};
    agreed(b, c, *tf, s);
  }
}

TEST(ClipBox, InvalidBoxesAreRefused) {
  const float nan = std::nanf("");
  for (ClipBox bad : {ClipBox{true, {0, 0, 0}, {nan, 1, 1}}, ClipBox{true, {2, 0, 0}, {1, 1, 1}},
                      ClipBox{true, {0, 0, -1e10f}, {1, 1, 1}},
                      ClipBox{true, {0, 0, 0}, {1, 1, INFINITY}}}) {
    RenderSettings s;
    s.clip_box = bad;
    Status st = validate(s);
    EXPECT_FALSE(st.ok());
    EXPECT_NE(st.message().find("clip box"), std::string::npos) << st.message();
  }
  RenderSettings s;
  s.clip_box = {false, {2, 0, 0}, {1, 1, 1}};  // not enabled: its corners do not matter
  EXPECT_TRUE(validate(s).ok());
  s.clip_box = {true, {1, 1, 1}, {1, 1, 1}};  // a flat box is a box: it keeps nothing
  EXPECT_TRUE(validate(s).ok());
}

}  // namespace
}  // namespace ra
