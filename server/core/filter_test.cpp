// The tricubic filter (Filter::tricubic): the B-spline's values and gradients against analytic
// cases, and frames that agree across partitions, kernels and brick counts as trilinear ones do.
#include <gtest/gtest.h>

#include <random>

#include "raycast.h"
#include "renderer.h"
#include "test_util.h"

namespace ra {
namespace {

// f(x, y, z) = 10 + 2x + y + 3z on a 20^3 grid, in bricks of 8 cells.
Volume linear_field() {
  Volume v;
  v.dims = {20, 20, 20};
  v.bytes.resize(20 * 20 * 20);
  for (int z = 0; z < 20; ++z)
    for (int y = 0; y < 20; ++y)
      for (int x = 0; x < 20; ++x) v.bytes[size_t((z * 20 + y) * 20 + x)] = uint8_t(10 + 2 * x + y + 3 * z);
  return v;
}

// Random positions (voxel coordinates) inside brick b whose 4x4x4 voxels lie inside the volume,
// in the brick sampler's local coordinates.
std::vector<Vec3> inside(const Brick& b, const Dims& dims, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<Vec3> out;
  while (int(out.size()) < n) {
    Vec3 p;
    bool ok = true;
    for (int a = 0; a < 3; ++a) {
      p[a] = float(b.lo[a]) + std::uniform_real_distribution<float>(0, float(b.cells[a]))(rng);
      ok &= p[a] >= 1 && p[a] < float(dims[a] - 3);
    }
    if (ok) out.push_back({p.x - float(b.lo[0] - 1), p.y - float(b.lo[1] - 1), p.z - float(b.lo[2] - 1)});
  }
  return out;
}

// A cubic B-spline reproduces linear functions: its value is the field's and its gradient the
// field's slope, exactly (to float rounding), in every brick, across brick borders alike.
TEST(Tricubic, ReproducesLinearFunctions) {
  const Volume v = linear_field();
  BrickedVolume b(v, 8);
  for (const Brick& brick : b.bricks()) {
    BrickSampler<uint8_t> s(b, brick);
    for (Vec3 p : inside(brick, v.dims, 50, unsigned(brick.id))) {
      const Vec3 world = p + s.origin;
      const float want = 10 + 2 * world.x + world.y + 3 * world.z;
      ASSERT_NEAR(s.tricubic(p), want, 2e-3f) << "brick " << brick.id;
      ASSERT_NEAR(s.sample(p), want, 2e-3f);  // trilinear agrees
      const Vec3 g = s.tricubic_gradient(p);
      ASSERT_NEAR(g.x, 2, 1e-3f);
      ASSERT_NEAR(g.y, 1, 1e-3f);
      ASSERT_NEAR(g.z, 3, 1e-3f);
    }
  }
}

// The gradient is the value's own derivative (central differences of the spline), and the value
// is smooth where trilinear has kinks: across a cell face its slope does not jump.
TEST(Tricubic, TheGradientIsTheValuesDerivative) {
  auto v = make_synthetic("blobs:32");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  const Brick& brick = b.bricks()[0];
  BrickSampler<uint8_t> s(b, brick);
  constexpr float h = 1e-2f;
  for (Vec3 p : inside(brick, v->dims, 200, 3)) {
    const Vec3 g = s.tricubic_gradient(p);
    for (int a = 0; a < 3; ++a) {
      Vec3 lo = p, hi = p;
      lo[a] -= h, hi[a] += h;
      const float numeric = (s.tricubic(hi) - s.tricubic(lo)) / (2 * h);
      ASSERT_NEAR(g[a], numeric, 0.02f + 0.01f * std::abs(numeric)) << "axis " << a;
    }
  }
  // The slopes of the value along x just below and just above the face x = 5 of cells: the
  // trilinear field's jump by the voxels' second difference, the spline's are continuous.
  double linear = 0, cubic = 0;
  for (int y = 3; y < 12; ++y)
    for (int z = 3; z < 12; ++z) {
      auto jump = [&](auto value) {
        auto at = [&](float x) { return value(Vec3{x + 1, float(y) + 1.3f, float(z) + 1.7f}); };
        return std::abs((at(5.011f) - at(5.001f)) - (at(4.999f) - at(4.989f))) / 0.01;
      };
      linear += jump([&](Vec3 p) { return s.sample(p); });
      cubic += jump([&](Vec3 p) { return s.tricubic(p); });
    }
  EXPECT_GT(linear, 81 * 0.5);  // kinks at the faces
  EXPECT_LT(cubic, 0.05 * linear);
}

// Frames of the tricubic filter agree across partitions, kernels (it takes the scalar one) and
// brick counts, shaded or not, and in MIP; they are not the trilinear frames.
TEST(Tricubic, PartitionsAndBrickCountsAgree) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  auto tf = transfer_function_preset("viridis", 255);
  ASSERT_TRUE(tf.ok());
  tf->opacity = {{0, 0}, {30, 0}, {160, 0.15f}, {255, 0.4f}};
  const std::vector<Camera> cams = test::random_cameras(6);
  for (Mode mode : {Mode::composite, Mode::mip})
    for (size_t i = 0; i < cams.size(); ++i) {
      RenderSettings s = test::small_frame();
      s.mode = mode;
      s.shading = mode == Mode::composite && i % 2 == 1;
      s.filter = Filter::tricubic;
      Image8 first;
      for (int edge : {64, 16}) {
        BrickedVolume b(*v, edge);
        Image8 im = test::agreed(b, cams[i], *tf, s);
        if (first.rgb.empty()) first = im;
        ASSERT_LE(max_channel_difference(first, im), 1) << "camera " << i << ", bricks of " << edge;
      }
      RenderSettings linear = s;
      linear.filter = Filter::linear;
      BrickedVolume b(*v, 16);
      const Image8 trilinear = test::render8(b, cams[i], *tf, linear);
      int lit = 0;
      for (uint8_t c : trilinear.rgb) lit += c > 8;
      if (lit > 100) {
        EXPECT_GT(max_channel_difference(first, trilinear), 1) << "camera " << i;
      }
    }
}

// A brick whose own values the transfer function hides can still show near its faces: the
// spline there reaches a voxel into its neighbours. Skipping such bricks changes nothing.
TEST(Tricubic, SkippingEmptyBricksChangesNothing) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 8);
  auto tf = transfer_function_preset("viridis", 255);
  ASSERT_TRUE(tf.ok());
  tf->opacity = {{0, 0}, {120, 0}, {121, 0.6f}, {255, 0.9f}};
  for (const Camera& c : test::random_cameras(5)) {
    RenderSettings s = test::small_frame();
    s.filter = Filter::tricubic;
    s.shading = true;
    FrameStats with, without;
    const Image8 skipped = test::render8(b, c, *tf, s, &with);
    s.skip_empty = false;
    const Image8 all = test::render8(b, c, *tf, s, &without);
    EXPECT_GT(with.bricks_skipped, 50);
    EXPECT_EQ(max_channel_difference(skipped, all), 0);
  }
}

// The sharpest case: a wall of 255 from x = 17 on, in bricks of 8. Brick [8, 16)'s own values are
// all 0, yet its samples just below x = 16 take a sixth of the wall's voxel 17: visible.
TEST(Tricubic, ABrickOfHiddenValuesShowsItsNeighboursEdge) {
  Volume v;
  v.dims = {32, 32, 32};
  v.bytes.resize(32 * 32 * 32);
  for (size_t i = 0; i < v.bytes.size(); ++i) v.bytes[i] = i % 32 >= 17 ? 255 : 0;
  BrickedVolume b(v, 8);
  TransferFunction tf;
  tf.opacity = {{0, 0}, {10, 0}, {20, 0.8f}, {255, 0.8f}};
  tf.color = {{0, 1, 1, 1}, {255, 1, 1, 1}};
  Camera c;  // down y, orthographic, rays 1/8 voxel apart around x = 16
  c.eye = {16, 100, 16};
  c.center = {16, 16, 16};
  c.up = {0, 0, 1};
  c.ortho_height = 6;
  RenderSettings s = test::small_frame();
  s.filter = Filter::tricubic;
  FrameStats with;
  const Image8 skipped = test::render8(b, c, tf, s, &with);
  s.skip_empty = false;
  const Image8 all = test::render8(b, c, tf, s);
  EXPECT_GT(with.bricks_skipped, 0);
  EXPECT_EQ(max_channel_difference(skipped, all), 0);
}

TEST(Tricubic, NamesRoundTrip) {
  for (Filter f : {Filter::linear, Filter::tricubic}) {
    Filter back = f == Filter::linear ? Filter::tricubic : Filter::linear;
    ASSERT_TRUE(parse_filter(filter_name(f), back));
    EXPECT_EQ(back, f);
  }
  Filter f = Filter::linear;
  EXPECT_FALSE(parse_filter("cubic", f));
  EXPECT_STREQ(filter_name(Filter::tricubic), "tricubic");
}

}  // namespace
}  // namespace ra
