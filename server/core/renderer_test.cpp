#include "renderer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <numeric>
#include <cstdlib>
#include <cstring>
#include <random>

#include "dynamic_resolution.h"
#include "test_util.h"

namespace ra {
namespace {

using test::kPartitions;
using test::random_cameras;

Volume filled(Dims d, uint8_t value) {
  Volume v;
  v.dims = d;
  v.bytes.assign(size_t(d[0]) * d[1] * d[2], value);
  return v;
}

TransferFunction constant_tf(float alpha) {
  TransferFunction tf;
  tf.opacity = {{0, alpha}, {255, alpha}};
  tf.color = {{0, 1, 1, 1}, {255, 1, 1, 1}};
  tf.unit_distance = 1;
  return tf;
}

TransferFunction blob_tf() {
  auto tf = transfer_function_preset("viridis", 255);
  RA_CHECK(tf.ok());
  tf->opacity = {{0, 0}, {30, 0}, {160, 0.15f}, {255, 0.4f}};
  return *tf;
}

// A homogeneous slab seen head-on in orthographic projection: each ray crosses exactly L = 32
// world units of material, so the accumulated opacity is 1 - (1 - alpha)^(L / unit_distance).
TEST(Renderer, HomogeneousCubeGivesClosedFormOpacity) {
  Volume v = filled({33, 33, 33}, 200);
  const float alpha = 0.05f;
  const float expected = 1 - std::pow(1 - alpha, 32.f);
  Camera c;
  c.eye = {16, 16, 42};
  c.center = {16, 16, 0};
  c.ortho_height = 40;
  for (int edge : {0, 8, 5}) {
    BrickedVolume b(v, edge);
    for (Partition p : kPartitions)
      for (float step : {1.f, 0.5f, 0.25f}) {
        RenderSettings s;
        s.width = s.height = 41;
        s.ert = 1;
        s.step = step;
        s.partition = p;
        s.threads = 2;
        Renderer r(b);
        ImageRGBA img;
        ASSERT_TRUE(r.render(c, constant_tf(alpha), s, img).ok());
        // Pixels whose rays run through the interior of the slab (world x, y in (1, 31)).
        for (int y = 12; y <= 28; ++y)
          for (int x = 12; x <= 28; ++x) {
            ASSERT_NEAR(img.at(x, y).a, expected, 1e-3)
                << "edge " << edge << " " << partition_name(p) << " step " << step;
            ASSERT_NEAR(img.at(x, y).r, expected, 1e-3);
          }
        // Rays that miss the volume stay clear.
        EXPECT_EQ(img.at(0, 0).a, 0);
      }
  }
}

// The same slab cut by clip planes: half its depth kept, seen from the kept side (the ray enters
// the clipped side at z = 16) and from the clipped side (it leaves it there); and a side cut.
TEST(Renderer, ClipPlanesCutExactly) {
  Volume v = filled({33, 33, 33}, 200);
  const float alpha = 0.05f;
  const float half = 1 - std::pow(1 - alpha, 16.f), full = 1 - std::pow(1 - alpha, 32.f);
  Camera c;
  c.eye = {16, 16, 42};
  c.center = {16, 16, 0};
  c.ortho_height = 40;
  for (int edge : {0, 8, 5})
    for (Partition p : kPartitions)
      for (bool packets : {true, false}) {
        BrickedVolume b(v, edge);
        Renderer r(b);
        RenderSettings s;
        s.width = s.height = 41;
        s.ert = 1;
        s.partition = p;
        s.packets = packets;
        s.threads = 2;
        ImageRGBA img;
        const std::string what = "edge " + std::to_string(edge) + " " + partition_name(p) +
                                 (packets ? " packets" : " scalar");
        for (ClipPlane plane : {ClipPlane{{0, 0, 1}, 16}, ClipPlane{{0, 0, -1}, -16}}) {
          s.clip = plane;
          ASSERT_TRUE(r.render(c, constant_tf(alpha), s, img).ok());
          for (int y = 12; y <= 28; ++y)
            for (int x = 12; x <= 28; ++x) ASSERT_NEAR(img.at(x, y).a, half, 2e-3) << what;
        }
        s.clip = {{1, 0, 0}, 16};  // keeps world x <= 16
        ASSERT_TRUE(r.render(c, constant_tf(alpha), s, img).ok());
        for (int y = 12; y <= 28; ++y) {
          for (int x = 12; x <= 18; ++x) ASSERT_NEAR(img.at(x, y).a, full, 1e-3) << what;
          for (int x = 22; x <= 28; ++x) ASSERT_EQ(img.at(x, y).a, 0) << what;
        }
      }
  RenderSettings bad;
  bad.clip = {{std::nanf(""), 0, 1}, 0};
  EXPECT_FALSE(validate(bad).ok());
}

TEST(Renderer, EmptyVolumeGivesTheBackground) {
  Volume v = filled({16, 16, 16}, 0);
  BrickedVolume b(v, 4);
  auto tf = transfer_function_preset("grayscale", 255);
  Camera c = orbit_camera(volume_box(v.dims, v.spacing), 20, 30, 1.5f);
  Renderer r(b);
  RenderSettings s;
  s.width = 32;
  s.height = 24;
  for (Partition p : kPartitions) {
    s.partition = p;
    ImageRGBA img;
    auto st = r.render(c, *tf, s, img);
    ASSERT_TRUE(st.ok());
    EXPECT_EQ(st->bricks_skipped, 64);
    Image8 out = to_rgb8(img, {0.2f, 0.4f, 0.6f});
    for (size_t i = 0; i < out.rgb.size(); i += 3) {
      ASSERT_EQ(out.rgb[i], 51);
      ASSERT_EQ(out.rgb[i + 1], 102);
      ASSERT_EQ(out.rgb[i + 2], 153);
    }
  }
}

// The three partitions give the same picture, and so do 1, 8, 64 and 512 bricks (no seams).
TEST(Renderer, PartitionsAndBrickCountsAgree) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  TransferFunction tf = blob_tf();
  std::vector<Camera> cams = random_cameras(20);
  std::vector<Image8> reference(cams.size());
  int64_t lit = 0;
  for (int edge : {64, 32, 16, 8}) {
    BrickedVolume b(*v, edge);
    ASSERT_EQ(b.bricks().size(), size_t(64 * 64 * 64 / (edge * edge * edge)));
    for (size_t i = 0; i < cams.size(); ++i) {
      for (bool shading : {false, true}) {
        if (shading && i % 4) continue;
        RenderSettings s = test::small_frame();
        s.shading = shading;
        Image8 first;
        for (Partition p : kPartitions) {
          s.partition = p;
          Image8 im = test::render8(b, cams[i], tf, s);
          if (p == kPartitions[0]) first = im;
          ASSERT_LE(max_channel_difference(first, im), 1)
              << "camera " << i << " bricks " << b.bricks().size() << " " << partition_name(p)
              << (shading ? " shaded" : "");
        }
        if (shading) continue;
        if (edge == 64) {
          reference[i] = first;
          for (uint8_t c : first.rgb) lit += c > 0;
        }
        ASSERT_LE(max_channel_difference(reference[i], first), 1)
            << "seams: camera " << i << " bricks " << b.bricks().size();
      }
    }
  }
  EXPECT_GT(lit, 20 * 72 * 56);  // the pictures are not empty
}

TEST(Renderer, SkippingEmptyBricksChangesNothing) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 8);
  TransferFunction tf = blob_tf();
  tf.opacity = {{0, 0}, {120, 0}, {121, 0.2f}, {255, 0.5f}};
  for (Partition p : kPartitions)
    for (const Camera& c : random_cameras(5)) {
      RenderSettings s;
      s.width = 64;
      s.height = 48;
      s.partition = p;
      FrameStats with, without;
      Image8 a = test::render8(b, c, tf, s, &with);
      s.skip_empty = false;
      Image8 im = test::render8(b, c, tf, s, &without);
      EXPECT_GT(with.bricks_skipped, 100);
      EXPECT_EQ(without.bricks_skipped, 0);
      EXPECT_LE(with.samples, without.samples);
      ASSERT_EQ(max_channel_difference(a, im), 0) << partition_name(p);
    }
}

// Early termination at 0.95 leaves at most 5% of a ray's light out: no channel moves by more than
// ceil(0.05 * 255) = 13 levels. At 1.0 it is off, which the tests above use.
TEST(Renderer, EarlyTerminationStaysWithinItsBound) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  TransferFunction tf = blob_tf();
  tf.opacity = {{0, 0}, {30, 0}, {100, 0.6f}, {255, 0.9f}};
  for (Partition p : kPartitions) {
    RenderSettings s;
    s.width = 80;
    s.height = 60;
    s.partition = p;
    s.ert = 1;
    Camera c = orbit_camera(volume_box(v->dims, v->spacing), 35, 25, 1.6f);
    FrameStats off, on;
    Image8 a = test::render8(b, c, tf, s, &off);
    s.ert = 0.95f;
    Image8 e = test::render8(b, c, tf, s, &on);
    EXPECT_LE(max_channel_difference(a, e), 13) << partition_name(p);
    EXPECT_LT(on.samples, off.samples) << partition_name(p);
  }
}

TEST(Renderer, MaximumIntensityProjection) {
  auto v = make_synthetic("sphere:33");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 8);
  auto tf = transfer_function_preset("grayscale", 255);
  tf->opacity = {{0, 1}, {255, 1}};
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 10, 10, 2);
  RenderSettings s;
  s.width = s.height = 33;
  s.mode = Mode::mip;
  Image8 first;
  for (Partition p : kPartitions) {
    s.partition = p;
    Image8 im = test::render8(b, c, *tf, s);
    if (p == kPartitions[0]) first = im;
    EXPECT_EQ(max_channel_difference(first, im), 0);
  }
  // The ray through the centre passes the sphere's peak (255 at the centre, within a voxel).
  EXPECT_GE(first.rgb[3 * (16 * 33 + 16)], 245);
  EXPECT_EQ(first.rgb[0], 0);
}

TEST(Renderer, StatisticsAddUp) {
  auto v = make_synthetic("blobs:48");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 12);
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 0, 0, 2);
  for (Partition p : kPartitions) {
    RenderSettings s;
    s.width = 64;
    s.height = 40;
    s.partition = p;
    s.threads = 2;
    FrameStats st;
    test::render8(b, c, blob_tf(), s, &st);
    EXPECT_EQ(st.rays, 64 * 40);
    EXPECT_GT(st.samples, 0);
    EXPECT_EQ(st.threads, 2);
    EXPECT_EQ(st.thread_busy_ms.size(), 2u);
    EXPECT_GT(st.load_balance, 0);
    EXPECT_LE(st.load_balance, 1);
    EXPECT_EQ(st.brick_cost_ns.size(), b.bricks().size());
    EXPECT_EQ(st.bricks_rendered + st.bricks_skipped + st.bricks_culled, int(b.bricks().size()));
    EXPECT_GT(st.bricks_rendered, 0);
    EXPECT_GT(st.ns_per_sample, 0);
  }
}

TEST(Renderer, RejectsBadSettingsAndCameras) {
  auto v = make_synthetic("blobs:8");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 0);
  Renderer r(b);
  ImageRGBA img;
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 0, 0, 2);
  RenderSettings s;
  s.width = 100000;
  EXPECT_NE(r.render(c, blob_tf(), s, img).message().find("image size"), std::string::npos);
  s = {};
  s.step = 0;
  EXPECT_FALSE(r.render(c, blob_tf(), s, img).ok());
  s = {};
  c.eye.y = std::nanf("");
  EXPECT_NE(r.render(c, blob_tf(), s, img).message().find("NaN"), std::string::npos);
}

TEST(Renderer, AnisotropicSpacingStretchesThePicture) {
  // A cube of voxels with spacing (1, 1, 2) is twice as deep as wide: seen from the side in
  // orthographic projection it covers twice the width it covers seen from the front.
  Volume v = filled({17, 17, 17}, 200);
  v.spacing = {1, 1, 2};
  BrickedVolume b(v, 8);
  auto width_seen = [&](Vec3 eye, Vec3 center) {
    Camera c;
    c.eye = eye;
    c.center = center;
    c.ortho_height = 64;
    RenderSettings s;
    s.width = s.height = 64;
    Image8 im = test::render8(b, c, constant_tf(0.2f), s);
    int n = 0;
    for (int x = 0; x < 64; ++x) n += im.rgb[3 * (32 * 64 + x)] > 0;
    return n;
  };
  int front = width_seen({8, 8, 100}, {8, 8, 16});
  int side = width_seen({100, 8, 16}, {8, 8, 16});
  EXPECT_NEAR(front, 16, 1);
  EXPECT_NEAR(side, 32, 1);
}

TEST(Renderer, DynamicResolutionCastsFewerRaysAndStaysClose) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 40, 20, 1.8f);
  RenderSettings s;
  s.width = 160;
  s.height = 120;
  FrameStats full, low;
  Image8 a = test::render8(b, c, blob_tf(), s, &full);
  s.resolution_level = 2;
  Image8 d = test::render8(b, c, blob_tf(), s, &low);
  EXPECT_LT(low.rays, full.rays / 2);
  EXPECT_GT(psnr(a, d), 28);
  // The centre of the screen is rendered at full resolution: identical there.
  for (int y = 50; y < 70; ++y)
    for (int x = 60; x < 100; ++x)
      for (int k = 0; k < 3; ++k)
        ASSERT_EQ(a.rgb[3 * (y * 160 + x) + k], d.rgb[3 * (y * 160 + x) + k]);
}

// Multiresolution: near bricks stay at full resolution, so a close view is unchanged; a far view
// samples coarser levels, taking far fewer samples for a picture close to the full one; a
// constant volume looks the same at every level.
TEST(Renderer, MultiresolutionSamplesFarBricksCoarser) {
  auto v = make_synthetic("blobs:128");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 32, 4);
  ASSERT_EQ(b.levels(), 4);
  const VolumeBox box = volume_box(v->dims, v->spacing);
  RenderSettings s;
  s.width = 96;
  s.height = 72;
  for (Partition p : kPartitions) {
    s.partition = p;
    for (float distance : {1.6f, 6.f}) {
      Camera c = orbit_camera(box, 30, 20, distance);
      FrameStats full, multi;
      s.multiresolution = false;
      Image8 a = test::render8(b, c, blob_tf(), s, &full);
      s.multiresolution = true;
      Image8 m = test::render8(b, c, blob_tf(), s, &multi);
      std::vector<uint8_t> levels = Renderer(b).levels(c, blob_tf(), s);
      int coarsest = *std::max_element(levels.begin(), levels.end());
      if (distance < 2) {
        // Rays about a voxel apart at 96x72 from 1.6 half-diagonals: level 0 or 1 only.
        EXPECT_LE(coarsest, 1) << partition_name(p);
      } else {
        EXPECT_GE(coarsest, 2) << partition_name(p);
        EXPECT_LT(multi.samples, full.samples * 7 / 10) << partition_name(p);
      }
      EXPECT_GT(psnr(a, m), 33) << partition_name(p) << " at distance " << distance;
    }
  }
  // A constant volume: each level's opacity is corrected for its longer step, so the picture
  // hardly changes (only where rays cross a brick face between two levels' sample lattices).
  Volume cube = filled({65, 65, 65}, 100);
  BrickedVolume cb(cube, 16, 3);
  Camera far = orbit_camera(volume_box(cube.dims, cube.spacing), 25, 35, 5.f);
  s.partition = Partition::object_blocked;
  s.multiresolution = false;
  Image8 a = test::render8(cb, far, constant_tf(0.02f), s);
  s.multiresolution = true;
  Image8 m = test::render8(cb, far, constant_tf(0.02f), s);
  EXPECT_LE(max_channel_difference(a, m), 6);
  EXPECT_GT(psnr(a, m), 40);
}

// On the real CT head, small and far enough that rays are one to three voxels apart.
TEST(Renderer, MultiresolutionStaysCloseOnTheCtHead) {
  std::string meta = test::ct_head_meta();
  if (meta.empty()) GTEST_SKIP() << "no CT head dataset (run scripts/setup.sh)";
  auto v = load_meta(meta);
  ASSERT_TRUE(v.ok()) << v.message();
  BrickedVolume b(*v, 32, 4);
  auto tf = transfer_function_preset("bone", 255);
  ASSERT_TRUE(tf.ok());
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 15, 3.f);
  RenderSettings s;
  s.width = 200;  // the gateway's smallest rung while moving: rays 1-3 voxels apart
  s.height = 150;
  FrameStats full, multi;
  Image8 a = test::render8(b, c, *tf, s, &full);
  s.multiresolution = true;
  Image8 m = test::render8(b, c, *tf, s, &multi);
  EXPECT_LT(multi.samples, full.samples);
  // Thin structures (the head rest, a voxel or two thick) fade at level 1: about 30 dB.
  double p = psnr(a, m);
  if (p < 28) {
    (void)write_png(test::output_dir() + "/ct_multires_full.png", a);
    (void)write_png(test::output_dir() + "/ct_multires_on.png", m);
  }
  EXPECT_GT(p, 28);
}

// Golden images of the real CT head. Regenerate with `make golden` after a deliberate change.
struct GoldenCase {
  const char* name;
  const char* preset;
  float azimuth, elevation, distance;
  Partition partition;
  bool shading;
  Mode mode;
  int level;
};

TEST(Renderer, GoldenImagesOfTheCtHead) {
  std::string meta = test::ct_head_meta();
  if (meta.empty()) GTEST_SKIP() << "no CT head dataset (run scripts/setup.sh)";
  auto v = load_meta(meta);
  ASSERT_TRUE(v.ok()) << v.message();
  BrickedVolume b(*v, 32);
  const GoldenCase cases[] = {
      {"ct_bone", "bone", 30, 15, 2.2f, Partition::object_blocked, false, Mode::composite, 0},
      {"ct_bone_shaded", "bone", -60, 25, 2.2f, Partition::image_tiled, true, Mode::composite, 0},
      {"ct_mip", "grayscale", 90, 0, 2.2f, Partition::bisection, false, Mode::mip, 0},
      {"ct_dynamic_resolution", "bone", 30, 15, 2.2f, Partition::object_blocked, true,
       Mode::composite, 2},
      {"ct_inside", "bone", 0, 0, 0.3f, Partition::object_blocked, true, Mode::composite, 0},
  };
  const bool update = std::getenv("RENDASUNDER_UPDATE_GOLDEN") != nullptr;
  const std::string dir = std::string(RENDASUNDER_SOURCE_DIR) + "/tests/golden/";
  for (const GoldenCase& g : cases) {
    auto tf = transfer_function_preset(g.preset, 255);
    Camera c = orbit_camera(volume_box(v->dims, v->spacing), g.azimuth, g.elevation, g.distance,
                            g.distance < 1 ? 70.f : 30.f);
    RenderSettings s;
    s.width = 256;
    s.height = 192;
    s.partition = g.partition;
    s.shading = g.shading;
    s.mode = g.mode;
    s.resolution_level = g.level;
    Image8 actual = test::render8(b, c, *tf, s);
    std::string path = dir + g.name + ".png";
    if (update) {
      ASSERT_TRUE(write_png(path, actual).ok());
      continue;
    }
    auto expected = read_png(path);
    ASSERT_TRUE(expected.ok()) << expected.message() << " (make golden writes it)";
    double p = psnr(actual, *expected);
    if (p < 40) {
      std::string out = test::output_dir() + "/" + g.name;
      (void)write_png(out + "_actual.png", actual);
      (void)write_png(out + "_expected.png", *expected);
      (void)write_png(out + "_diff.png", difference_image(actual, *expected));
    }
    EXPECT_GE(p, 40) << g.name << ": see build/test-output/" << g.name << "_*.png";
  }
}

// The same volume at 16 bits, values multiplied by `factor`, and its transfer function alike.
Volume widened(const Volume& v8, int factor) {
  Volume v16 = v8;
  v16.bits = 16;
  v16.bytes.resize(v8.bytes.size() * 2);
  for (int64_t i = 0; i < v8.voxel_count(); ++i)
    v16.voxels<uint16_t>()[i] = uint16_t(v8.voxels<uint8_t>()[i] * factor);
  return v16;
}

TransferFunction widened(TransferFunction tf, int factor) {
  for (auto& p : tf.opacity) p.value *= float(factor);
  for (auto& p : tf.color) p.value *= float(factor);
  return tf;
}

// A 16-bit volume holding the 8-bit values times 257 renders the same picture as the 8-bit one
// with the transfer function scaled alike (the 16-bit table has 4096 entries over 0..max).
TEST(Renderer, SixteenBitVolumesRenderLikeEightBit) {
  auto v8 = make_synthetic("blobs:40");
  ASSERT_TRUE(v8.ok());
  Volume v16 = widened(*v8, 257);
  TransferFunction tf8 = blob_tf(), tf16 = widened(tf8, 257);
  BrickedVolume b8(*v8, 16), b16(v16, 16);
  Camera c = orbit_camera(volume_box(v8->dims, v8->spacing), 20, 30, 1.7f);
  RenderSettings s;
  s.width = 80;
  s.height = 60;
  Image8 a = test::render8(b8, c, tf8, s), b = test::render8(b16, c, tf16, s);
  EXPECT_GT(psnr(a, b), 35);
}

// The object partition reads each brick into L2 before its rays march: the same picture and the
// same samples as without, for 8- and 16-bit voxels and several brick edges.
TEST(Renderer, ReadingBricksAheadChangesNothing) {
  auto v8 = make_synthetic("blobs:64");
  ASSERT_TRUE(v8.ok());
  Volume v16 = widened(*v8, 40);
  for (const Volume* v : {&*v8, &v16})
    for (int edge : {16, 24, 64}) {
      BrickedVolume b(*v, edge);
      const TransferFunction tf = v->bits == 8 ? blob_tf() : widened(blob_tf(), 40);
      for (const Camera& c : random_cameras(3)) {
        RenderSettings s;
        s.width = 64;
        s.height = 48;
        s.partition = Partition::object_blocked;
        FrameStats ahead, left;
        Image8 a = test::render8(b, c, tf, s, &ahead);
        s.prefetch = false;
        Image8 im = test::render8(b, c, tf, s, &left);
        ASSERT_EQ(max_channel_difference(a, im), 0) << v->bits << " bits, edge " << edge;
        EXPECT_EQ(ahead.samples, left.samples);
      }
    }
}

// The AVX-512 packet kernel against the scalar reference: same samples, same picture.
TEST(Renderer, PacketsMatchTheScalarKernel) {
  auto v8 = make_synthetic("blobs:64");
  ASSERT_TRUE(v8.ok());
  Volume v16 = widened(*v8, 40);
  TransferFunction tf16 = widened(blob_tf(), 40);
  for (const Volume* v : {&*v8, &v16}) {
    BrickedVolume b(*v, 16);
    const TransferFunction& tf = v->bits == 8 ? blob_tf() : tf16;
    for (const Camera& c : random_cameras(10))
      for (float ert : {1.f, 0.95f})
        for (Partition partition : kPartitions) {
          RenderSettings s;
          s.width = 70;
          s.height = 50;
          s.ert = ert;
          s.shading = partition == Partition::bisection;
          s.partition = partition;
          s.resolution_level = ert < 1 ? 2 : 0;
          FrameStats with, without;
          Image8 a = test::render8(b, c, tf, s, &with);
          s.packets = false;
          Image8 im = test::render8(b, c, tf, s, &without);
          ASSERT_LE(max_channel_difference(a, im), 1)
              << v->bits << " bits, ert " << ert << " " << partition_name(partition)
              << (s.shading ? " shaded" : "");
          // Packets skip samples in empty macrocells; together they make up the scalar count
          // (with early termination, half precision may stop a ray a sample sooner or later).
          double packet_total = double(with.samples + with.samples_skipped);
          if (ert >= 1) EXPECT_EQ(packet_total, double(without.samples));
          else EXPECT_NEAR(packet_total, double(without.samples), 0.002 * double(without.samples));
        }
  }
}

// A frame rendered window by window, strips of rows as a cluster renders a costly one, has the
// whole frame's pixels inside each window and nothing outside it. (At full density only:
// dynamic resolution's upsampling reads rays across a window's edges.)
TEST(Renderer, WindowsHoldTheWholeFramesPixels) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  const TransferFunction tf = blob_tf();
  for (const Camera& c : random_cameras(6))
    for (Mode mode : {Mode::composite, Mode::mip}) {
      RenderSettings s;
      s.width = 70;
      s.height = 53;
      s.shading = mode == Mode::composite;
      s.mode = mode;
      s.partition = Partition::object_blocked;
      Renderer whole_r(b);
      ImageRGBA whole;
      ASSERT_TRUE(whole_r.render(c, tf, s, whole).ok());
      int64_t samples = 0;
      for (PixelRect w : {PixelRect{0, 0, 70, 17}, PixelRect{0, 17, 70, 35}, PixelRect{0, 35, 70, 53},
                          PixelRect{13, 5, 41, 30}}) {
        s.window = w;
        Renderer r(b);
        ImageRGBA part;
        auto st = r.render(c, tf, s, part);
        ASSERT_TRUE(st.ok()) << st.message();
        if (w.x0 == 0) samples += st->samples;
        float inside = 0, outside = 0;
        for (int y = 0; y < s.height; ++y)
          for (int x = 0; x < s.width; ++x) {
            const Rgba &p = part.at(x, y), &q = whole.at(x, y);
            if (contains(w, {x, y, x + 1, y + 1}))
              inside = std::max({inside, std::abs(p.r - q.r), std::abs(p.a - q.a)});
            else
              outside = std::max(outside, p.a);
          }
        EXPECT_LE(inside, 1e-6f) << "window " << w.y0 << ".." << w.y1 << " mode " << int(mode);
        EXPECT_EQ(outside, 0);
      }
      s.window = {};
      FrameStats all;
      (void)test::render8(b, c, tf, s, &all);
      EXPECT_EQ(samples, all.samples);  // the strips together take the frame's samples
    }
}

TEST(Renderer, RejectsWindowsOutsideTheImage) {
  auto v = make_synthetic("blobs:32");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  Renderer r(b);
  ImageRGBA im;
  RenderSettings s;
  s.width = 40;
  s.height = 30;
  for (PixelRect w : {PixelRect{0, 0, 41, 30}, PixelRect{0, -1, 40, 30}, PixelRect{5, 5, 5, 9},
                      PixelRect{0, 20, 40, 10}}) {
    s.window = w;
    auto st = r.render(random_cameras(1)[0], blob_tf(), s, im);
    ASSERT_FALSE(st.ok());
    EXPECT_NE(st.message().find("window"), std::string::npos) << st.message();
  }
  s.window = {0, 0, 40, 10};
  s.partition = Partition::image_tiled;
  EXPECT_FALSE(r.render(random_cameras(1)[0], blob_tf(), s, im).ok());
}

// The image partition across a cluster: windows rendered apart and finished, each by a renderer
// of its own (a worker), give the whole frame's pixels, at full density and reduced (upsampled
// from the rays around each window too), composite and MIP. A brick that meets the window must
// be loaded.
TEST(Renderer, WindowsOfTheImagePartitionAssembleIntoTheFrame) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  const TransferFunction tf = blob_tf();
  const std::vector<PixelRect> strips{{0, 0, 70, 20}, {0, 20, 70, 21}, {0, 21, 70, 53}};
  const PixelRect inner{13, 5, 41, 30};
  for (const Camera& c : random_cameras(4))
    for (Partition p : {Partition::image_tiled, Partition::bisection})
      for (Mode mode : {Mode::composite, Mode::mip})
        for (int level : {0, 2}) {
          RenderSettings s;
          s.width = 70, s.height = 53;
          s.shading = mode == Mode::composite;
          s.mode = mode;
          s.partition = p;
          s.resolution_level = level;
          ImageRGBA whole;
          ASSERT_TRUE(Renderer(b).render(c, tf, s, whole).ok());
          ImageRGBA frame;
          frame.resize(s.width, s.height);
          int64_t samples = 0;
          Renderer strip_renderer(b);  // its buffers reused from strip to strip
          for (const PixelRect& w : strips) {
            s.window = w;
            // Every pixel is written: none keeps what the image held before.
            ImageRGBA part;
            part.resize(w.width(), w.height());
            std::fill(part.pixels.begin(), part.pixels.end(), Rgba{0.5f, 0.25f, 0.75f, 0.5f});
            auto st = strip_renderer.render_window(c, tf, s, part);
            ASSERT_TRUE(st.ok()) << st.message();
            ASSERT_EQ(part.width, w.width());
            ASSERT_EQ(part.height, w.height());
            samples += st->samples;
            // Each of its rows' time, from its tiles': together the threads' busy time.
            ASSERT_EQ(st->row_cost_ns.size(), size_t(w.height()));
            const double rows = std::accumulate(st->row_cost_ns.begin(), st->row_cost_ns.end(), 0.0);
            const double busy = std::accumulate(st->thread_busy_ms.begin(), st->thread_busy_ms.end(), 0.0);
            if (level == 0) {
              EXPECT_NEAR(rows * 1e-6, busy, 1e-6 * busy + 1e-9);
            }
            for (int y = 0; y < w.height(); ++y)
              for (int x = 0; x < w.width(); ++x) frame.at(w.x0 + x, w.y0 + y) = part.at(x, y);
          }
          // Reduced windows trace a few rays of their neighbours', which march in other packets:
          // the same to within the packet kernel's rounding.
          const float tolerance = level > 0 ? 1e-4f : 1e-6f;
          auto most = [&](const ImageRGBA& got, PixelRect w) {
            float m = 0;
            for (int y = w.y0; y < w.y1; ++y)
              for (int x = w.x0; x < w.x1; ++x) {
                const Rgba &a = got.at(x - w.x0, y - w.y0), &q = whole.at(x, y);
                m = std::max({m, std::abs(a.r - q.r), std::abs(a.g - q.g), std::abs(a.a - q.a)});
              }
            return m;
          };
          EXPECT_LE(most(frame, {0, 0, s.width, s.height}), tolerance)
              << partition_name(p) << " mode " << int(mode) << " level " << level;
          s.window = inner;
          ImageRGBA part;
          ASSERT_TRUE(Renderer(b).render_window(c, tf, s, part).ok());
          EXPECT_LE(most(part, inner), tolerance) << partition_name(p) << " level " << level;
          s.window = {};
          if (level == 0) {  // the strips' rays are the frame's
            FrameStats all;
            (void)test::render8(b, c, tf, s, &all);
            EXPECT_EQ(samples, all.samples);
          }
        }
  // From a file, with only the bricks that meet the window loaded: the same pixels; one fewer
  // is an error that says so.
  auto opened = BrickedVolume::open_raw(test::write_raw(*v, "window"), v->dims, 8, v->spacing, 16);
  ASSERT_TRUE(opened.ok()) << opened.message();
  BrickedVolume& lazy = **opened;
  RenderSettings s;
  s.width = 70, s.height = 53;
  s.partition = Partition::image_tiled;
  s.window = {0, 0, 70, 20};
  const Camera c = random_cameras(1)[0];
  Renderer r(lazy);
  auto fp = r.footprints(c, tf, s);
  ASSERT_TRUE(fp.ok());
  ASSERT_FALSE(fp->front_to_back.empty());
  ASSERT_LT(fp->front_to_back.size(), lazy.bricks().size());
  for (int brick : fp->front_to_back) ASSERT_TRUE(lazy.load(brick).ok());
  ImageRGBA part, want;
  ASSERT_TRUE(r.render_window(c, tf, s, part).ok());
  ASSERT_TRUE(Renderer(b).render_window(c, tf, s, want).ok());
  ASSERT_EQ(part.pixels.size(), want.pixels.size());
  EXPECT_EQ(std::memcmp(part.pixels.data(), want.pixels.data(), sizeof(Rgba) * part.pixels.size()), 0);
  lazy.evict(fp->front_to_back[0]);
  auto st = r.render_window(c, tf, s, part);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("not loaded"), std::string::npos) << st.message();
  s.partition = Partition::object_blocked;
  EXPECT_FALSE(r.render_window(c, tf, s, part).ok());
}

// A projection told to stop ends with an error, before its bricks are done.
TEST(Renderer, CancelledProjectionEnds) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  Renderer r(b);
  RenderSettings s;
  std::vector<int> all(b.bricks().size());
  std::iota(all.begin(), all.end(), 0);
  std::vector<BrickTile> tiles;
  std::atomic<bool> cancel{false};
  auto st = r.project(random_cameras(1)[0], blob_tf(), s, all, tiles, &cancel);
  ASSERT_TRUE(st.ok());
  EXPECT_GT(st->samples, 0);
  cancel = true;
  st = r.project(random_cameras(1)[0], blob_tf(), s, all, tiles, &cancel);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("cancelled"), std::string::npos);
}

// Jittered frames: the same jitter gives the same picture in every partition and bricking (each
// ray's samples move along it, in every brick alike), another jitter another picture, and the
// mean of eight comes closer to a step of 1/8 than the frame without jitter.
TEST(Renderer, JitterAgreesAcrossPartitionsAndAccumulatesTowardsAFinerStep) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  const TransferFunction tf = blob_tf();
  const Camera c = random_cameras(3)[2];
  RenderSettings s = test::small_frame();
  s.jitter = 3;
  Image8 first;
  for (int edge : {64, 16, 8}) {
    BrickedVolume b(*v, edge);
    for (Partition p : kPartitions) {
      s.partition = p;
      Image8 im = test::render8(b, c, tf, s);
      if (first.rgb.empty()) first = im;
      ASSERT_LE(max_channel_difference(first, im), 1) << "edge " << edge << " " << partition_name(p);
    }
  }
  BrickedVolume b(*v, 16);
  s.partition = Partition::object_blocked;
  s.jitter = 0;
  const Image8 plain = test::render8(b, c, tf, s);
  s.jitter = 4;
  EXPECT_GT(max_channel_difference(first, test::render8(b, c, tf, s)), 0);
  Renderer r(b);
  ImageRGBA mean;
  ASSERT_TRUE(r.render_accumulated(c, tf, s, 8, mean).ok());
  s.jitter = 0;
  s.step = 0.125f;
  const Image8 fine = test::render8(b, c, tf, s);
  const double before = psnr(fine, plain), after = psnr(fine, to_rgb8(mean, {0, 0, 0}));
  EXPECT_GT(after, before + 3) << before << " dB without jitter, " << after << " dB the mean of 8";
}

}  // namespace
}  // namespace ra
