#include "flight_path.h"

#include <gtest/gtest.h>

#include <cmath>

namespace ra {
namespace {

const VolumeBox kBox{{0, 0, 0}, {200, 100, 50}};

TEST(FlightPath, SuitesHaveTheThesisFrameCounts) {
  auto axis = load_flight_path(flight_path_dir() + "/axisorbit.json", kBox);
  ASSERT_TRUE(axis.ok()) << axis.message();
  EXPECT_EQ(axis->keyframes.size(), 132u);
  auto typical = load_flight_path(flight_path_dir() + "/typicalview.json", kBox);
  ASSERT_TRUE(typical.ok()) << typical.message();
  EXPECT_EQ(typical->keyframes.size(), 150u);
  // typicalview comes back to where it started.
  const Camera &a = typical->keyframes.front().camera, &b = typical->keyframes.back().camera;
  EXPECT_LT(length(a.eye - b.eye), 1e-3f * kBox.half_diagonal());
}

TEST(FlightPath, AxisorbitTurnsAboutEachAxis) {
  auto p = load_flight_path(flight_path_dir() + "/axisorbit.json", kBox);
  ASSERT_TRUE(p.ok());
  const auto& k = p->keyframes;
  Vec3 c = kBox.centre();
  float d = 3.5f * kBox.half_diagonal();
  auto dir = [&](int frame) { return (k[frame - 1].camera.eye - c) / d; };
  EXPECT_NEAR(dir(1).z, 1, 1e-5);   // from +Z
  EXPECT_NEAR(dir(17).x, -1, 1e-5); // a quarter turn about Y: looking down X
  EXPECT_NEAR(dir(33).z, -1, 1e-5); // half a turn
  EXPECT_NEAR(dir(50).y, 1, 1e-5);  // a quarter turn about X: looking down Y
  EXPECT_NEAR(dir(83).z, 1, 1e-5);  // about Z the view direction stays, the up turns
  EXPECT_NEAR(k[82].camera.up.x, 1, 1e-5);
  for (const auto& kf : k) EXPECT_NEAR(length(kf.camera.eye - c), d, 1e-2);
}

TEST(FlightPath, WorldSpaceAndErrors) {
  auto p = parse_flight_path(
      R"({"space": "world", "keyframes": [{"t": 0, "eye": [0, 0, 10], "center": [0, 0, 0],
          "up": [0, 1, 0], "fov": 45}]})", kBox);
  ASSERT_TRUE(p.ok()) << p.message();
  EXPECT_EQ(p->keyframes[0].camera.fov_deg, 45);
  EXPECT_FALSE(parse_flight_path("[]", kBox).ok());
  EXPECT_FALSE(parse_flight_path(R"({"keyframes": []})", kBox).ok());
  auto bad = parse_flight_path(
      R"({"keyframes": [{"eye": [0, 0, 0], "center": [0, 0, 0], "up": [0, 1, 0]}]})", kBox);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("keyframe 0"), std::string::npos);
  EXPECT_FALSE(load_flight_path("/no/such/path.json", kBox).ok());
}

}  // namespace
}  // namespace ra
