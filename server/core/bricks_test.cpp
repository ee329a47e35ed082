#include "bricks.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

namespace ra {
namespace {

TEST(Bricks, GhostBorderMatchesTheVolume) {
  auto v = make_synthetic("blobs:20x17x13");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 6);
  EXPECT_EQ(b.grid()[0], 4);  // 19 cells / 6
  EXPECT_EQ(b.grid()[1], 3);  // 16 cells
  EXPECT_EQ(b.grid()[2], 2);  // 12 cells
  const uint8_t* src = v->voxels<uint8_t>();
  for (const Brick& br : b.bricks()) {
    const uint8_t* p = b.voxels<uint8_t>(br);
    int lo = 255, hi = 0;
    for (int z = 0; z < br.stored[2]; ++z)
      for (int y = 0; y < br.stored[1]; ++y)
        for (int x = 0; x < br.stored[0]; ++x) {
          int gx = std::clamp(br.lo[0] - 1 + x, 0, 19), gy = std::clamp(br.lo[1] - 1 + y, 0, 16),
              gz = std::clamp(br.lo[2] - 1 + z, 0, 12);
          uint8_t want = src[gx + 20 * (gy + 17 * gz)];
          ASSERT_EQ(p[x + br.stored[0] * (y + br.stored[1] * z)], want);
          if (x >= 1 && x <= br.cells[0] + 1 && y >= 1 && y <= br.cells[1] + 1 && z >= 1 &&
              z <= br.cells[2] + 1)
            lo = std::min<int>(lo, want), hi = std::max<int>(hi, want);
        }
    EXPECT_EQ(br.min, lo);
    EXPECT_EQ(br.max, hi);
  }
}

TEST(Bricks, WholeVolumeIsOneBrick) {
  auto v = make_synthetic("sphere:9x5x7");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 0);
  EXPECT_EQ(b.bricks().size(), 1u);
  EXPECT_EQ(b.bricks()[0].cells[0], 8);
  EXPECT_EQ(b.bricks()[0].cells[1], 4);
}

TEST(Bricks, AutoEdgeFitsHalfOfL2) {
  AutoBrick a = auto_brick_edge(8);
  EXPECT_GE(a.edge, 8);
  EXPECT_EQ(a.edge % 8, 0);
  long stored = long(a.edge + 3) * (a.edge + 3) * (a.edge + 3);
  EXPECT_LE(stored, std::max(a.l2_bytes / 2, 11L * 11 * 11));
  EXPECT_LE(auto_brick_edge(16).edge, a.edge);
}

}  // namespace
}  // namespace ra

namespace ra {
namespace {

std::string write_raw(const Volume& v, const std::string& name) {
  auto p = std::filesystem::temp_directory_path() / ("ra_bricks_test_" + name + ".raw");
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(v.bytes.data()), std::streamsize(v.bytes.size()));
  return p.string();
}

TEST(Bricks, OpenedFileKnowsEveryRangeAndLoadsOnDemand) {
  auto v = make_synthetic("blobs:30x26x22");
  ASSERT_TRUE(v.ok());
  BrickedVolume memory(*v, 8);
  auto opened = BrickedVolume::open_raw(write_raw(*v, "lazy"), v->dims, 8, v->spacing, 8);
  ASSERT_TRUE(opened.ok()) << opened.message();
  BrickedVolume& lazy = **opened;
  ASSERT_EQ(lazy.bricks().size(), memory.bricks().size());
  EXPECT_EQ(lazy.resident_bytes(), 0u);
  EXPECT_EQ(lazy.value_max(), memory.value_max());
  for (size_t b = 0; b < memory.bricks().size(); ++b) {
    EXPECT_EQ(lazy.bricks()[b].min, memory.bricks()[b].min);
    EXPECT_EQ(lazy.bricks()[b].max, memory.bricks()[b].max);
  }
  for (size_t m = 0; m < memory.macrocell_ranges().size(); ++m) {
    EXPECT_EQ(lazy.macrocell_ranges()[m].min, memory.macrocell_ranges()[m].min);
    EXPECT_EQ(lazy.macrocell_ranges()[m].max, memory.macrocell_ranges()[m].max);
  }
  const Brick& b = lazy.bricks()[5];
  EXPECT_FALSE(lazy.resident(5));
  ASSERT_TRUE(lazy.load(5).ok());
  EXPECT_TRUE(lazy.resident(5));
  EXPECT_EQ(lazy.resident_bytes(), lazy.brick_bytes(b));
  EXPECT_EQ(0, std::memcmp(lazy.voxels<uint8_t>(b), memory.voxels<uint8_t>(memory.bricks()[5]),
                           lazy.brick_bytes(b)));
  lazy.evict(5);
  EXPECT_FALSE(lazy.resident(5));
  EXPECT_EQ(lazy.resident_bytes(), 0u);
  EXPECT_FALSE(lazy.load(100000).ok());
}

TEST(Bricks, OpenRejectsMissingAndTruncatedFiles) {
  EXPECT_FALSE(BrickedVolume::open_raw("/no/such.raw", {4, 4, 4}, 8, {1, 1, 1}, 2).ok());
  auto v = make_synthetic("sphere:8");
  ASSERT_TRUE(v.ok());
  auto r = BrickedVolume::open_raw(write_raw(*v, "short"), {8, 8, 9}, 8, {1, 1, 1}, 4);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.message().find("bytes"), std::string::npos);
}

}  // namespace
}  // namespace ra
