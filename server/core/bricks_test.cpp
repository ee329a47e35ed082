#include "bricks.h"

#include <gtest/gtest.h>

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
