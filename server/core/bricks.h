// The volume cut into roughly cubical bricks, each contiguous in memory.
//
// Along each axis a brick owns `cells` cells starting at voxel `lo` (cell i spans voxels i..i+1), so
// neighbouring bricks share their face voxels. Each brick stores its cells+1 corner voxels plus a
// one-voxel ghost border on every side (cells+3 voxels per axis, clamped to the volume's edge):
// trilinear samples and central-difference gradients taken anywhere in the brick's cells never read
// outside the brick, and every brick computes the same value at the same point, so there are no seams.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "volume.h"

namespace ra {

struct Brick {
  int id = 0;     // index in BrickedVolume::bricks()
  Dims index{};   // position in the brick grid
  Dims lo{};      // first owned cell (voxel index)
  Dims cells{};   // owned cells per axis
  Dims stored{};  // stored voxels per axis: cells + 3
  size_t offset = 0;  // voxels stored before this brick's, were all bricks in memory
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
  // Every brick in memory, copied from the volume. edge: owned cells per brick along each axis;
  // 0 (or >= the volume) makes one brick.
  BrickedVolume(const Volume& volume, int edge);
  // Bricks loaded on demand from a raw file (X fastest, little-endian), memory-mapped. Every
  // brick's value ranges are computed here, in one pass over the file, so transfer-function
  // skipping and the cluster's planning know all bricks while memory holds only the loaded ones.
  static Result<std::unique_ptr<BrickedVolume>> open_raw(const std::string& path, const Dims& dims,
                                                         int bits, Vec3 spacing, int edge);
  ~BrickedVolume();
  BrickedVolume(const BrickedVolume&) = delete;
  BrickedVolume& operator=(const BrickedVolume&) = delete;

  // Bricks of an opened file come and go (not while a frame renders): load reads the brick's
  // voxels from the file, evict frees them. A volume built from memory has every brick resident.
  Status load(int brick);
  // Takes a brick's stored voxels (as voxels<T>() gives them) from elsewhere: another worker.
  Status install(int brick, const uint8_t* stored, size_t bytes);
  void evict(int brick);
  bool resident(int brick) const { return data_[brick] != nullptr; }
  size_t resident_bytes() const;
  size_t brick_bytes(const Brick& b) const {
    return size_t(b.stored[0]) * b.stored[1] * b.stored[2] * size_t(bits_ / 8);
  }

  const Dims& dims() const { return dims_; }
  Vec3 spacing() const { return spacing_; }
  int bits() const { return bits_; }
  int value_max() const { return value_max_; }
  int edge() const { return edge_; }
  const Dims& grid() const { return grid_; }
  const std::vector<Brick>& bricks() const { return bricks_; }
  // Stored voxels of a resident brick, X fastest, element 0 at global voxel lo - 1; readable a
  // few bytes past the end (the packet kernel's gathers).
  template <class T>
  const T* voxels(const Brick& b) const {
    RA_CHECK(data_[b.id] != nullptr);
    return reinterpret_cast<const T*>(data_[b.id]);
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
  BrickedVolume(const Dims& dims, Vec3 spacing, int bits, int edge);  // the grid, no voxels
  // Copies brick b out of a whole X-fastest grid into dst and records its value ranges.
  template <class T>
  void copy_brick(const T* grid, Brick& b, T* dst);
  void copy_brick(const uint8_t* grid, Brick& b, uint8_t* dst);

  Dims dims_{};
  Vec3 spacing_;
  int bits_ = 8;
  int value_max_ = 0;
  int edge_ = 0;
  Dims grid_{};
  std::vector<Brick> bricks_;
  std::vector<float> planes_[3];
  std::vector<ValueRange> macrocell_ranges_;
  std::vector<uint8_t*> data_;       // per brick, null when not resident
  uint8_t* block_ = nullptr;         // all bricks in one allocation (built from memory)
  const uint8_t* mapped_ = nullptr;  // the raw file (opened), or null
  size_t mapped_bytes_ = 0;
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
