#include "camera.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace ra {
namespace {

TEST(Camera, RejectsNaNAndDegenerateCameras) {
  Camera c;
  EXPECT_TRUE(validate(c).ok());
  c.eye.x = std::numeric_limits<float>::quiet_NaN();
  EXPECT_NE(validate(c).message().find("NaN"), std::string::npos);
  c = Camera{};
  c.center = c.eye;
  EXPECT_FALSE(validate(c).ok());
  c = Camera{};
  c.up = c.center - c.eye;
  EXPECT_NE(validate(c).message().find("parallel"), std::string::npos);
  c = Camera{};
  c.fov_deg = 180;
  EXPECT_FALSE(validate(c).ok());
  c = Camera{};
  c.near = -1;
  EXPECT_FALSE(validate(c).ok());
}

TEST(Camera, CentrePixelLooksAtTheCentre) {
  Camera c;
  c.eye = {1, 2, 10};
  c.center = {1, 2, 0};
  View v(c, 101, 51);
  Vec3 o, d;
  v.ray(50, 25, o, d);
  EXPECT_NEAR(d.z, -1, 1e-6);
  float sx, sy;
  ASSERT_TRUE(v.project({1, 2, 0}, sx, sy));
  EXPECT_NEAR(sx, 50, 1e-3);
  EXPECT_NEAR(sy, 25, 1e-3);
  // Up in the world is up on the screen (smaller y).
  ASSERT_TRUE(v.project({1, 3, 0}, sx, sy));
  EXPECT_LT(sy, 25);
}

TEST(Camera, ProjectInvertsRay) {
  Camera c;
  c.eye = {3, -2, 5};
  c.center = {0, 0, 0};
  c.up = {0, 0, 1};
  c.fov_deg = 50;
  for (bool ortho : {false, true}) {
    c.ortho_height = ortho ? 4.f : 0.f;
    View v(c, 64, 48);
    Vec3 o, d;
    v.ray(10, 30, o, d);
    float sx, sy;
    ASSERT_TRUE(v.project(o + d * 3.f, sx, sy));
    EXPECT_NEAR(sx, 10, 1e-3);
    EXPECT_NEAR(sy, 30, 1e-3);
  }
}

TEST(Camera, OrbitDistanceInHalfDiagonals) {
  VolumeBox box{{0, 0, 0}, {2, 4, 4}};
  Camera c = orbit_camera(box, 0, 0, 2);
  EXPECT_NEAR(length(c.eye - box.centre()), 2 * box.half_diagonal(), 1e-5);
  EXPECT_NEAR(c.eye.z, box.centre().z + 2 * box.half_diagonal(), 1e-5);
  Camera top = orbit_camera(box, 30, 90, 2);
  EXPECT_TRUE(validate(top).ok());
}

}  // namespace
}  // namespace ra
