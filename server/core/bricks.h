// The volume cut into roughly cubical bricks, each contiguous in memory.
//
// Along each axis a brick owns `cells` cells starting at voxel `lo` (cell i spans voxels i..i+1), so
// neighbouring bricks share their face voxels. Each brick stores its cells+1 corner voxels plus a
// one-voxel ghost border on every side (cells+3 voxels per axis, clamped to the volume's edge):
// trilinear samples and central-difference gradients taken anywhere in the brick's cells never read
// outside the brick, and every brick computes the same value at the same point, so there are no seams.
#pragma once

#include <memory>
#include <vector>

#include "volume.h"

namespace ra {

struct Brick {
  Dims index{};   // position in the brick grid
  Dims lo{};      // first owned cell (voxel index)
  Dims cells{};   // owned cells per axis
  Dims stored{};  // stored voxels per axis: cells + 3
  size_t offset = 0;  // first stored voxel in BrickedVolume storage (in voxels)
  int min = 0, max = 0;  // value range over the brick's corner voxels
  // Empty-space skipping inside the brick: cubes of kMacrocell cells, each with the value range
  // of its corner voxels, X fastest; macrocell m of the brick is macrocell_offset + m.
  Dims macrocells{};
  size_t macrocell_offset = 0;
};

constexpr int kMacrocell = 8;  // cells per macrocell edge

struct ValueRange {
  uint16_t min, max;
};

class BrickedVolume {
 public:
  // edge: owned cells per brick along each axis; 0 (or >= the volume) makes one brick.
  BrickedVolume(const Volume& volume, int edge);

  const Dims& dims() const { return dims_; }
  Vec3 spacing() const { return spacing_; }
  int bits() const { return bits_; }
  int value_max() const { return value_max_; }
  int edge() const { return edge_; }
  const Dims& grid() const { return grid_; }
  const std::vector<Brick>& bricks() const { return bricks_; }
  size_t stored_bytes() const { return voxels_ * size_t(bits_ / 8); }
  // Stored voxels of brick b, X fastest, element 0 at global voxel lo - 1.
  template <class T>
  const T* voxels(const Brick& b) const {
    return reinterpret_cast<const T*>(storage_.get()) + b.offset;
  }
  // Value ranges of every brick's macrocells (see Brick::macrocells).
  const std::vector<ValueRange>& macrocell_ranges() const { return macrocell_ranges_; }
  // World-space box of the brick's cells.
  Vec3 brick_lo_world(const Brick& b) const;
  Vec3 brick_hi_world(const Brick& b) const;
  // Brick-grid plane positions in voxel coordinates along axis a: planes(a)[i] is the first cell of
  // brick row i, planes(a)[grid[a]] the last voxel of the volume.
  const std::vector<float>& planes(int a) const { return planes_[a]; }

 private:
  template <class T>
  void copy_bricks(const Volume& v);

  Dims dims_{};
  Vec3 spacing_;
  int bits_ = 8;
  int value_max_ = 0;
  int edge_ = 0;
  Dims grid_{};
  std::vector<Brick> bricks_;
  std::vector<float> planes_[3];
  std::vector<ValueRange> macrocell_ranges_;
  size_t voxels_ = 0;
  std::unique_ptr<uint8_t[], void (*)(uint8_t*)> storage_{nullptr, [](uint8_t*) {}};
};

// Brick edge (in cells) chosen from the L2 cache size: the largest multiple of 8 whose stored brick
// fills at most half of L2 (chapter 4 found 0.5-1x L2 best; the other half holds the lookup table,
// the tile and the rays). Reports the L2 size it used.
struct AutoBrick {
  int edge;
  long l2_bytes;
};
AutoBrick auto_brick_edge(int bits);

}  // namespace ra
