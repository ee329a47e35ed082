#include "volume.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace ra {
namespace {

std::string temp_file(const std::string& name, const std::string& contents) {
  auto p = std::filesystem::temp_directory_path() / ("ra_volume_test_" + name);
  std::ofstream(p, std::ios::binary) << contents;
  return p.string();
}

TEST(Volume, LoadsRawWithSpacing) {
  std::string bytes(2 * 3 * 4, '\0');
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = char(i);
  auto v = load_raw(temp_file("ok.raw", bytes), {2, 3, 4}, 8, {1, 2, 3});
  ASSERT_TRUE(v.ok()) << v.message();
  EXPECT_EQ(v->voxels<uint8_t>()[1 + 2 * (2 + 3 * 3)], 1 + 2 * (2 + 3 * 3));
  EXPECT_EQ(v->spacing.z, 3);
}

TEST(Volume, Loads16BitLittleEndian) {
  std::string bytes = {char(0x34), char(0x12)};
  bytes += std::string(2 * 2 * 2 * 2 - 2, '\0');
  auto v = load_raw(temp_file("16.raw", bytes), {2, 2, 2}, 16, {1, 1, 1});
  ASSERT_TRUE(v.ok()) << v.message();
  EXPECT_EQ(v->voxels<uint16_t>()[0], 0x1234);
  EXPECT_EQ(v->value_max(), 0x1234);
}

TEST(Volume, MissingFileNamesIt) {
  auto v = load_raw("/nonexistent/x.raw", {2, 2, 2}, 8, {1, 1, 1});
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.message().find("/nonexistent/x.raw"), std::string::npos);
}

TEST(Volume, TruncatedFileSaysSo) {
  auto v = load_raw(temp_file("short.raw", std::string(7, 'a')), {2, 2, 2}, 8, {1, 1, 1});
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.message().find("truncated"), std::string::npos) << v.message();
  EXPECT_NE(v.message().find("2x2x2"), std::string::npos) << v.message();
}

TEST(Volume, DimsThatDoNotMatchTheFile) {
  auto v = load_raw(temp_file("long.raw", std::string(9, 'a')), {2, 2, 2}, 8, {1, 1, 1});
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.message().find("wrong dims"), std::string::npos) << v.message();
}

TEST(Volume, ZeroAndAbsurdDims) {
  EXPECT_FALSE(validate_dims({0, 4, 4}, 8).ok());
  EXPECT_FALSE(validate_dims({1, 4, 4}, 8).ok());
  EXPECT_FALSE(validate_dims({-3, 4, 4}, 8).ok());
  EXPECT_FALSE(validate_dims({100000, 4, 4}, 8).ok());
  EXPECT_FALSE(validate_dims({30000, 30000, 30000}, 8).ok());
  EXPECT_FALSE(validate_dims({4, 4, 4}, 12).ok());
  EXPECT_TRUE(validate_dims({4, 4, 4}, 16).ok());
}

TEST(Volume, BadSpacing) {
  auto v = load_raw(temp_file("sp.raw", std::string(8, 'a')), {2, 2, 2}, 8, {1, 0, 1});
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.message().find("spacing"), std::string::npos);
}

TEST(Volume, MetaJson) {
  auto dir = std::filesystem::temp_directory_path() / "ra_volume_test_meta";
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "v.raw", std::ios::binary) << std::string(3 * 2 * 2, 'b');
  std::ofstream(dir / "meta.json") << R"({"name": "tiny", "raw_file": "v.raw", "dims": [3, 2, 2],
    "dtype": "uint8", "spacing_mm": [0.5, 0.5, 2]})";
  auto v = load_meta((dir / "meta.json").string());
  ASSERT_TRUE(v.ok()) << v.message();
  EXPECT_EQ(v->name, "tiny");
  EXPECT_EQ(v->dims[0], 3);
  EXPECT_FLOAT_EQ(v->spacing.z, 2);

  std::ofstream(dir / "bad.json") << "{not json";
  auto b = load_meta((dir / "bad.json").string());
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.message().find("not a JSON object"), std::string::npos);

  std::ofstream(dir / "float.json") << R"({"raw_file": "v.raw", "dims": [3, 2, 2], "dtype": "float32"})";
  auto f = load_meta((dir / "float.json").string());
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.message().find("float32"), std::string::npos);
}

TEST(Volume, SyntheticIsDeterministic) {
  auto a = make_synthetic("blobs:24"), b = make_synthetic("blobs:24");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->bytes, b->bytes);
  EXPECT_GT(a->value_max(), 100);
  auto c = make_synthetic("sphere:10x12x14");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->dims[2], 14);
  EXPECT_FALSE(make_synthetic("teapot:10").ok());
  EXPECT_FALSE(make_synthetic("blobs").ok());
  EXPECT_FALSE(make_synthetic("blobs:0").ok());
  EXPECT_FALSE(make_synthetic("blobs:1x2").ok());
}

}  // namespace
}  // namespace ra
