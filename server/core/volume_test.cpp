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

TEST(Volume, CoarserLevelsFollowTheFormat) {
  EXPECT_EQ(coarser_dims({301, 300, 2}), (Dims{151, 151, 2}));
  // A constant volume stays constant.
  Volume c;
  c.dims = {9, 6, 5};
  c.bytes.assign(9 * 6 * 5, 77);
  Volume d = downsample(c);
  EXPECT_EQ(d.dims, (Dims{5, 4, 3}));
  EXPECT_EQ(d.spacing.x, 2);
  for (uint8_t x : d.bytes) ASSERT_EQ(x, 77);
  // A ramp along x: (1, 2, 1) / 4 around every even voxel, clamped at the ends, rounded half up.
  Volume r;
  r.dims = {6, 2, 2};
  const int row[6] = {0, 10, 20, 30, 40, 51};
  for (int i = 0; i < 4; ++i)
    for (int x = 0; x < 6; ++x) r.bytes.push_back(uint8_t(row[x]));
  Volume rd = downsample(r);
  ASSERT_EQ(rd.dims, (Dims{4, 2, 2}));
  // x = 0: (0 + 0 + 10) / 4 -> 2.5 -> 3;  2: (10 + 40 + 30) / 4 = 20;  4: (30 + 80 + 51) / 4 =
  // 40.25 -> 40;  6 (beyond, clamped to 5): 51.
  const uint8_t want[4] = {3, 20, 40, 51};
  for (int i = 0; i < 4; ++i) EXPECT_EQ(rd.bytes[i], want[i]) << i;
  // 16-bit voxels too.
  Volume w;
  w.dims = {3, 2, 2};
  w.bits = 16;
  w.bytes.resize(3 * 2 * 2 * 2);
  for (int i = 0; i < 12; ++i) w.voxels<uint16_t>()[i] = uint16_t(60000 + (i % 3) * 1000);
  Volume wd = downsample(w);
  ASSERT_EQ(wd.dims, (Dims{2, 2, 2}));
  EXPECT_EQ(wd.voxels<uint16_t>()[0], 60250);  // (60000 * 3 + 61000) / 4
  EXPECT_EQ(wd.voxels<uint16_t>()[1], 61750);  // (61000 + 62000 * 3) / 4
}

}  // namespace
}  // namespace ra
