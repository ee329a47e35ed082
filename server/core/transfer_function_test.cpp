#include "transfer_function.h"

#include <gtest/gtest.h>

#include <cmath>

namespace ra {
namespace {

TEST(TransferFunction, PresetsExistAndUnknownIsNamed) {
  for (const auto& name : transfer_function_presets())
    EXPECT_TRUE(transfer_function_preset(name, 255).ok()) << name;
  auto bad = transfer_function_preset("rainbow", 255);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("rainbow"), std::string::npos);
  EXPECT_NE(bad.message().find("viridis"), std::string::npos);
}

TEST(TransferFunction, OpacityCorrectedForTheStep) {
  TransferFunction tf;
  tf.opacity = {{0, 0.2f}, {255, 0.2f}};
  tf.color = {{0, 1, 0.5f, 0}, {255, 1, 0.5f, 0}};
  tf.unit_distance = 2;
  SampleTable t = build_sample_table(tf, 8, 255, 0.5f, 1);
  ASSERT_EQ(t.entries.size(), 256u);
  float a = 1 - std::pow(0.8f, 0.25f);
  EXPECT_NEAR(t.entries[100].a, a, 1e-6);
  EXPECT_NEAR(t.entries[100].g, 0.5f * a, 1e-6);  // premultiplied
  // Four samples of half a unit... eight of a quarter: the same opacity as one unit distance.
  EXPECT_NEAR(1 - std::pow(1 - t.entries[7].a, 4.f), 0.2f, 1e-5);
}

TEST(TransferFunction, SixteenBitTableSpansTheData) {
  TransferFunction tf;
  tf.opacity = {{0, 0}, {1000, 0}, {1001, 0.5f}};
  tf.color = {{0, 1, 1, 1}};
  SampleTable t = build_sample_table(tf, 16, 4000, 1, 1);
  EXPECT_EQ(t.entries.size(), 4096u);
  EXPECT_FALSE(t.visible(0, 990));
  EXPECT_TRUE(t.visible(0, 1100));
  EXPECT_TRUE(t.visible(3900, 4000));
}

TEST(TransferFunction, Json) {
  auto tf = transfer_function_from_json(
      R"({"opacity": [[0, 0], [128, 0.5]], "color": [[0, 1, 0, 0], [255, 0, 0, 1]], "unit_distance": 3})");
  ASSERT_TRUE(tf.ok()) << tf.message();
  EXPECT_EQ(tf->opacity.size(), 2u);
  EXPECT_EQ(tf->unit_distance, 3);
  EXPECT_FALSE(transfer_function_from_json("[]").ok());
  EXPECT_FALSE(transfer_function_from_json(R"({"opacity": [[0, 2]], "color": [[0, 1, 1, 1]]})").ok());
  EXPECT_FALSE(transfer_function_from_json(R"({"opacity": [[5, 0], [1, 0]], "color": [[0, 1, 1, 1]]})").ok());
  EXPECT_FALSE(transfer_function_from_json(R"({"opacity": [[0, 0]]})").ok());
}

}  // namespace
}  // namespace ra

TEST(TransferFunction, JsonRoundTrip) {
  auto tf = ra::transfer_function_preset("bone", 255);
  ASSERT_TRUE(tf.ok());
  tf->unit_distance = 2;
  auto back = ra::transfer_function_from_json(ra::transfer_function_to_json(*tf));
  ASSERT_TRUE(back.ok()) << back.message();
  ASSERT_EQ(back->opacity.size(), tf->opacity.size());
  ASSERT_EQ(back->color.size(), tf->color.size());
  for (size_t i = 0; i < tf->opacity.size(); ++i) {
    EXPECT_FLOAT_EQ(back->opacity[i].value, tf->opacity[i].value);
    EXPECT_FLOAT_EQ(back->opacity[i].alpha, tf->opacity[i].alpha);
  }
  for (size_t i = 0; i < tf->color.size(); ++i) EXPECT_FLOAT_EQ(back->color[i].g, tf->color[i].g);
  EXPECT_FLOAT_EQ(back->unit_distance, 2);
}

// Gradient opacity in the JSON form: read, written back, and its bad shapes refused by name.
TEST(TransferFunction, GradientOpacityJson) {
  const std::string base = R"("opacity": [[0, 0], [255, 0.5]], "color": [[0, 1, 1, 1]])";
  auto tf = ra::transfer_function_from_json("{" + base + R"(, "gradient_opacity": [[0, 0], [12.5, 1]]})");
  ASSERT_TRUE(tf.ok()) << tf.message();
  ASSERT_EQ(tf->gradient_opacity.size(), 2u);
  EXPECT_FLOAT_EQ(tf->gradient_opacity[1].magnitude, 12.5f);
  auto back = ra::transfer_function_from_json(ra::transfer_function_to_json(*tf));
  ASSERT_TRUE(back.ok());
  ASSERT_EQ(back->gradient_opacity.size(), 2u);
  EXPECT_FLOAT_EQ(back->gradient_opacity[1].factor, 1);
  // Without the key: none, and none is written.
  auto plain = ra::transfer_function_from_json("{" + base + "}");
  ASSERT_TRUE(plain.ok());
  EXPECT_TRUE(plain->gradient_opacity.empty());
  EXPECT_EQ(ra::transfer_function_to_json(*plain).find("gradient"), std::string::npos);
  for (const char* bad : {R"("gradient_opacity": 3)", R"("gradient_opacity": [[0, 1, 2]])",
                          R"("gradient_opacity": [[5, 0], [1, 1]])", R"("gradient_opacity": [[-1, 0]])",
                          R"("gradient_opacity": [[0, 1.5]])", R"("gradient_opacity": [["a", 1]])"}) {
    auto r = ra::transfer_function_from_json("{" + base + ", " + bad + "}");
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.message().find("gradient"), std::string::npos) << r.message();
  }
}

// The factor table: the curve sampled over [0, the last magnitude], its last factor beyond.
TEST(TransferFunction, GradientFactorTable) {
  ra::TransferFunction tf;
  tf.opacity = {{0, 0.5f}};
  tf.color = {{0, 1, 1, 1}};
  ra::SampleTable none = ra::build_sample_table(tf, 8, 255, 1, 1);
  EXPECT_TRUE(none.gradient_factor.empty());
  tf.gradient_opacity = {{10, 0.2f}, {51, 1}};
  ra::SampleTable t = ra::build_sample_table(tf, 8, 255, 1, 1);
  ASSERT_EQ(t.gradient_factor.size(), size_t(ra::kGradientEntries));
  EXPECT_FLOAT_EQ(t.gradient_scale, 5);
  EXPECT_FLOAT_EQ(t.gradient_factor[0], 0.2f);        // below the first point: its factor
  EXPECT_NEAR(t.gradient_factor[150], 0.2f + 0.8f * 20 / 41, 1e-6);  // magnitude 30
  EXPECT_FLOAT_EQ(t.gradient_factor[255], 1);
}
