// Label maps: ids never interpolated (the corner id weighing most), one colour each, shaded from the boundaries of
// the visible labels; every partition and kernel agree.
#include <gtest/gtest.h>

#include "renderer.h"
#include "test_util.h"

namespace ra {
namespace {

constexpr Rgba kRed{1, 0, 0, 1}, kGreen{0, 1, 0, 1}, kBlue{0, 0, 1, 1};

TransferFunction label_map(std::initializer_list<std::pair<int, Rgba>> labels) {
  TransferFunction tf;
  for (const auto& [id, c] : labels) tf.labels.push_back({id, c.r, c.g, c.b, c.a});
  return tf;
}

// labels:48 cut by a plane through its ball (id 3, inside id 1), seen head-on along -x: the cut
// face is id 1 (red) with a disk of id 3 (blue). Interpolated ids would ring the disk with 2.
struct CutFace {
  Volume v = *make_synthetic("labels:48");
  float ball_x = 23.5f - 0.125f * 47;
  Camera camera() const {
    Camera c;
    c.eye = {ball_x + 60, 23.5f, 23.5f};
    c.center = {ball_x, 23.5f, 23.5f};
    c.ortho_height = 30;
    return c;
  }
  RenderSettings settings() const {
    RenderSettings s = test::small_frame();
    s.clip = {{1, 0, 0}, ball_x};  // keep x <= the ball's centre: id 1's side
    return s;
  }
};

int count(const Image8& im, uint8_t r, uint8_t g, uint8_t b) {
  int n = 0;
  for (size_t i = 0; i < im.rgb.size(); i += 3)
    n += im.rgb[i] == r && im.rgb[i + 1] == g && im.rgb[i + 2] == b;
  return n;
}

TEST(Labels, ABoundaryShowsNoThirdColour) {
  CutFace cut;
  BrickedVolume b(cut.v, 16);
  // Opaque labels: each pixel is its first visible sample's colour, so red, blue or black.
  const Image8 im = test::render8(b, cut.camera(), label_map({{1, kRed}, {2, kGreen}, {3, kBlue}}),
                                  cut.settings());
  const int red = count(im, 255, 0, 0), blue = count(im, 0, 0, 255), black = count(im, 0, 0, 0);
  EXPECT_GT(blue, 100);
  EXPECT_GT(red, blue);
  EXPECT_EQ(red + blue + black, im.width * im.height) << "a pixel of another colour";
  EXPECT_EQ(count(im, 0, 255, 0), 0);
}

TEST(Labels, AHiddenLabelsColourLeavesTheFrame) {
  auto v = make_synthetic("labels:48");
  BrickedVolume b(*v, 16);
  const Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 1.8f);
  RenderSettings s = test::small_frame();
  Rgba hidden = kRed;
  hidden.a = 0;
  const Image8 shown = test::render8(b, c, label_map({{1, kRed}, {2, kGreen}, {3, kBlue}}), s);
  const Image8 without = test::render8(b, c, label_map({{1, hidden}, {2, kGreen}, {3, kBlue}}), s);
  EXPECT_GT(count(shown, 255, 0, 0), 200);
  EXPECT_EQ(count(without, 255, 0, 0), 0);
  EXPECT_GT(count(without, 0, 0, 255), 20);  // the ball id 1 hid is seen now
  EXPECT_EQ(count(shown, 0, 0, 255), 0);
}

// Shaded and not, from several cameras: the partitions and the kernels (a label map's rays march
// one by one whatever packets says) agree within 1/255; multiresolution samples level 0 only.
TEST(Labels, PartitionsAgreeAndCoarserLevelsAreNeverSampled) {
  auto v = make_synthetic("labels:64");
  BrickedVolume b(*v, 16, 4);
  ASSERT_GT(b.levels(), 1);
  TransferFunction tf = *transfer_function_preset("labels", 255);
  tf.labels[0].a = 0.3f;  // id 1 translucent
  int64_t lit = 0;
  for (const Camera& c : test::random_cameras(6))
    for (bool shading : {false, true}) {
      RenderSettings s = test::small_frame();
      s.shading = shading;
      const Image8 im = test::agreed(b, c, tf, s);
      for (uint8_t x : im.rgb) lit += x > 0;
      s.multiresolution = true;
      EXPECT_EQ(max_channel_difference(im, test::render8(b, c, tf, s)), 0);
      for (int l : Renderer(b).levels(c, tf, s)) EXPECT_EQ(l, 0);
    }
  EXPECT_GT(lit, 6 * 72 * 56);
}

// Empty macrocells (the background, hidden labels) are jumped, not sampled: fewer samples, the
// same picture.
TEST(Labels, EmptySpaceIsSkippedExactly) {
  auto v = make_synthetic("labels:64");
  BrickedVolume b(*v, 32);
  const Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 1.8f);
  for (bool shading : {false, true}) {
    RenderSettings s = test::small_frame();
    s.shading = shading;
    FrameStats skipping, every;
    const Image8 a = test::render8(b, c, *transfer_function_preset("labels", 255), s, &skipping);
    s.skip_empty = false;
    const Image8 im = test::render8(b, c, *transfer_function_preset("labels", 255), s, &every);
    EXPECT_EQ(max_channel_difference(a, im), 0);
    EXPECT_LT(skipping.samples * 2, every.samples);
  }
}

// Shading: the cut face of the opaque box (id 1 and 2, flat) is lit as a surface facing the
// light, and the box's silhouette darker, not one flat colour everywhere.
TEST(Labels, ShadingFollowsTheVisibleLabels) {
  auto v = make_synthetic("labels:64");
  BrickedVolume b(*v, 16);
  const Camera c = orbit_camera(volume_box(v->dims, v->spacing), 40, 30, 1.8f);
  RenderSettings s = test::small_frame();
  s.shading = true;
  const TransferFunction tf = label_map({{1, kRed}, {2, kRed}, {3, kBlue}});
  const Image8 im = test::render8(b, c, tf, s);
  int min_r = 255, max_r = 0;
  for (size_t i = 0; i < im.rgb.size(); i += 3)
    if (im.rgb[i] > 0) min_r = std::min<int>(min_r, im.rgb[i]), max_r = std::max<int>(max_r, im.rgb[i]);
  EXPECT_GT(max_r - min_r, 60) << "three faces at different angles to the headlight";
  EXPECT_EQ(count(im, 0, 0, 255), 0);  // the ball stays hidden inside
}

TEST(Labels, JsonRoundTripsAndBadMapsAreRefused) {
  auto tf = transfer_function_from_json(R"({"labels": {"1": [1, 0, 0, 1], "300": [0, 0.5, 1, 0.25]}})");
  ASSERT_TRUE(tf.ok()) << tf.message();
  ASSERT_EQ(tf->labels.size(), 2u);
  auto again = transfer_function_from_json(transfer_function_to_json(*tf));
  ASSERT_TRUE(again.ok()) << again.message();
  EXPECT_EQ(again->labels.size(), 2u);
  EXPECT_TRUE(again->is_labels());
  for (const char* bad : {
           R"({"labels": {}})", R"({"labels": []})", R"({"labels": {"x": [1, 0, 0, 1]}})",
           R"({"labels": {"-1": [1, 0, 0, 1]}})", R"({"labels": {"65536": [1, 0, 0, 1]}})",
           R"({"labels": {"1": [1, 0, 0]}})", R"({"labels": {"1": [2, 0, 0, 1]}})",
           R"({"labels": {"1": [1, 0, 0, 1]}, "opacity": [[0, 1]]})",
           R"({"labels": {"1": [1, 0, 0, 1]}, "gradient_opacity": [[0, 1]]})",
           R"({"labels": {"1": [1, 0, 0, 1], "01": [1, 0, 0, 1]}})"})
    EXPECT_FALSE(transfer_function_from_json(bad).ok()) << bad;
  EXPECT_TRUE(transfer_function_from_json(R"({"labels": {"1": [1, 0, 0, 1]}, "opacity": [], "color": []})").ok());
  // The preset: ids 1..255, each its own colour.
  const TransferFunction p = *transfer_function_preset("labels", 255);
  ASSERT_EQ(p.labels.size(), 255u);
  for (size_t i = 1; i < p.labels.size(); ++i) {
    const auto &a = p.labels[i - 1], &b = p.labels[i];
    EXPECT_GT(std::abs(a.r - b.r) + std::abs(a.g - b.g) + std::abs(a.b - b.b), 0.1f) << b.id;
  }
}

}  // namespace
}  // namespace ra
