#include "bricks.h"
#include "test_util.h"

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

TEST(Bricks, OpenedFileKnowsEveryRangeAndLoadsOnDemand) {
  auto v = make_synthetic("blobs:30x26x22");
  ASSERT_TRUE(v.ok());
  BrickedVolume memory(*v, 8);
  auto opened = BrickedVolume::open_raw(test::write_raw(*v, "lazy"), v->dims, 8, v->spacing, 8);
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
  auto r = BrickedVolume::open_raw(test::write_raw(*v, "short"), {8, 8, 9}, 8, {1, 1, 1}, 4);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.message().find("bytes"), std::string::npos);
}

// A brick store written as server/ingest/FORMAT.md says (the ingester's tests check its own).
std::string write_store(const Volume& v0, const std::string& name, int chunk, int levels) {
  auto dir = std::filesystem::temp_directory_path() / ("ra_bricks_test_store_" + name);
  std::filesystem::create_directories(dir);
  std::string meta = R"({"format": "rendasunder-store/1", "dims": [)" + std::to_string(v0.dims[0]) +
                     "," + std::to_string(v0.dims[1]) + "," + std::to_string(v0.dims[2]) +
                     R"(], "dtype": "uint8", "spacing_mm": [1, 1, 1], "chunk": )" +
                     std::to_string(chunk) + R"(, "levels": [)";
  Volume v = v0;
  for (int k = 0; k < levels; ++k) {
    if (k) v = downsample(v);
    ChunkGrid g(v.dims, chunk);
    std::vector<uint8_t> chunks(g.voxels(), 0);
    std::vector<ValueRange> ranges(g.voxels() >> (3 * g.shift), ValueRange{255, 0});
    for (int z = 0; z < v.dims[2]; ++z)
      for (int y = 0; y < v.dims[1]; ++y)
        for (int x = 0; x < v.dims[0]; ++x) {
          uint8_t value = v.bytes[(size_t(z) * v.dims[1] + y) * v.dims[0] + x];
          chunks[g.index(x, y, z)] = value;
          // A voxel is a corner of the cells of its own chunk and of the chunk below it.
          for (int dz = 0; dz < 2; ++dz)
            for (int dy = 0; dy < 2; ++dy)
              for (int dx = 0; dx < 2; ++dx) {
                int cx = x - dx, cy = y - dy, cz = z - dz;
                if (cx < 0 || cy < 0 || cz < 0) continue;
                if (dx && (x % chunk)) continue;
                if (dy && (y % chunk)) continue;
                if (dz && (z % chunk)) continue;
                ValueRange& r = ranges[g.chunk_of(cx, cy, cz)];
                r = {std::min<uint16_t>(r.min, value), std::max<uint16_t>(r.max, value)};
              }
        }
    std::string file = "level" + std::to_string(k);
    std::ofstream(dir / (file + ".chunks"), std::ios::binary)
        .write(reinterpret_cast<const char*>(chunks.data()), std::streamsize(chunks.size()));
    std::ofstream(dir / (file + ".ranges"), std::ios::binary)
        .write(reinterpret_cast<const char*>(ranges.data()),
               std::streamsize(ranges.size() * sizeof(ValueRange)));
    meta += std::string(k ? "," : "") + R"({"dims": [)" + std::to_string(v.dims[0]) + "," +
            std::to_string(v.dims[1]) + "," + std::to_string(v.dims[2]) +
            R"(], "spacing_mm": [)" + std::to_string(1 << k) + "," + std::to_string(1 << k) + "," +
            std::to_string(1 << k) + R"(], "file": ")" + file + R"(.chunks", "ranges": ")" + file +
            R"(.ranges"})";
  }
  std::ofstream(dir / "meta.json") << meta << "]}";
  return (dir / "meta.json").string();
}

// Bricks and levels of a brick store load as the volume built in memory has them, on pages of
// their own or in their places of one block (keep_all: a worker without a memory budget), where
// an evicted brick loads or installs again.
TEST(Bricks, StoreLoadsBricksAndLevelsLikeMemory) {
  auto v = make_synthetic("blobs:45x38x30");
  ASSERT_TRUE(v.ok());
  BrickedVolume memory(*v, 16, 3);
  ASSERT_EQ(memory.levels(), 3);  // edges 16, 8, 4
  auto meta = read_meta(write_store(*v, "blobs", 16, 4));
  ASSERT_TRUE(meta.ok()) << meta.message();
  for (bool kept : {false, true}) {
    SCOPED_TRACE(kept ? "kept all" : "pages of their own");
    auto opened = BrickedVolume::open(*meta, 16);
    ASSERT_TRUE(opened.ok()) << opened.message();
    BrickedVolume& lazy = **opened;
    if (kept) lazy.keep_all();
    ASSERT_EQ(lazy.levels(), 3);  // the store has 4, the edge allows 3
    EXPECT_EQ(lazy.resident_bytes(), 0u);
    for (int k = 0; k < 3; ++k) {
      const BrickedVolume& m = memory.level(k);
      BrickedVolume& l = lazy.level(k);
      ASSERT_EQ(l.grid(), memory.grid());
      ASSERT_EQ(l.bricks().size(), m.bricks().size());
      // Before loading: the chunks' ranges, which contain the bricks' own.
      for (size_t b = 0; b < m.bricks().size(); ++b) {
        EXPECT_LE(l.bricks()[b].min, m.bricks()[b].min);
        EXPECT_GE(l.bricks()[b].max, m.bricks()[b].max);
      }
      for (size_t i = 0; i < m.macrocell_ranges().size(); ++i) {
        EXPECT_LE(l.macrocell_ranges()[i].min, m.macrocell_ranges()[i].min);
        EXPECT_GE(l.macrocell_ranges()[i].max, m.macrocell_ranges()[i].max);
      }
      // After: the same voxels and ranges as the volume built in memory.
      uint64_t version = l.ranges_version();
      for (size_t b = 0; b < m.bricks().size(); ++b) {
        ASSERT_TRUE(l.load(int(b)).ok());
        const Brick& lb = l.bricks()[b];
        ASSERT_EQ(0, std::memcmp(l.voxels<uint8_t>(lb), m.voxels<uint8_t>(m.bricks()[b]),
                                 l.brick_bytes(lb)))
            << "level " << k << " brick " << b;
        EXPECT_EQ(lb.min, m.bricks()[b].min);
        EXPECT_EQ(lb.max, m.bricks()[b].max);
      }
      EXPECT_GT(l.ranges_version(), version);
      for (size_t i = 0; i < m.macrocell_ranges().size(); ++i)
        ASSERT_EQ(l.macrocell_ranges()[i].max, m.macrocell_ranges()[i].max);
      // A coarse brick covers its fine brick's world box.
      for (size_t b = 0; b < m.bricks().size(); ++b)
        for (int a = 0; a < 3; ++a) {
          EXPECT_EQ(l.brick_lo_world(l.bricks()[b])[a], lazy.brick_lo_world(lazy.bricks()[b])[a]);
          EXPECT_GE(l.brick_hi_world(l.bricks()[b])[a], lazy.brick_hi_world(lazy.bricks()[b])[a]);
        }
      // Evicted, a brick is gone until it is loaded or installed again.
      const Brick& one = m.bricks()[3];
      l.evict(3);
      EXPECT_FALSE(l.resident(3));
      ASSERT_TRUE(l.install(3, m.voxels<uint8_t>(one), m.brick_bytes(one)).ok());
      ASSERT_TRUE(l.resident(3));
      EXPECT_EQ(0, std::memcmp(l.voxels<uint8_t>(l.bricks()[3]), m.voxels<uint8_t>(one),
                               m.brick_bytes(one)));
      l.evict(3);
      ASSERT_TRUE(l.load(3).ok());
      EXPECT_EQ(0, std::memcmp(l.voxels<uint8_t>(l.bricks()[3]), m.voxels<uint8_t>(one),
                               m.brick_bytes(one)));
    }
  }
  auto whole = load_meta(meta->levels[0].path.substr(0, meta->levels[0].path.rfind('/')) +
                         "/meta.json");
  ASSERT_TRUE(whole.ok()) << whole.message();
  EXPECT_EQ(whole->bytes, v->bytes);
}

TEST(Bricks, StoreFilesThatDoNotMatchAreRefused) {
  auto v = make_synthetic("sphere:20");
  ASSERT_TRUE(v.ok());
  std::string meta_path = write_store(*v, "short", 8, 2);
  std::string dir = meta_path.substr(0, meta_path.rfind('/'));
  std::filesystem::resize_file(dir + "/level1.chunks", 100);
  auto meta = read_meta(meta_path);
  ASSERT_TRUE(meta.ok()) << meta.message();
  auto opened = BrickedVolume::open(*meta, 8);
  ASSERT_FALSE(opened.ok());
  EXPECT_NE(opened.message().find("level1.chunks"), std::string::npos) << opened.message();
  EXPECT_NE(opened.message().find("truncated"), std::string::npos) << opened.message();
  // Levels whose dims do not follow the format.
  std::string text;
  {
    std::ifstream in(meta_path);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  text.replace(text.find("[11,11,11]"), 10, "[12,11,11]");
  std::ofstream(meta_path) << text;
  auto bad = read_meta(meta_path);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("level 1: dims 12x11x11 should be 11x11x11"), std::string::npos)
      << bad.message();
}

}  // namespace
}  // namespace ra
