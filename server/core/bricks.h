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
  // 0 (or >= the volume) makes one brick. levels > 1 adds coarser levels for multiresolution,
  // made with downsample() (as many as the edge allows, see level()).
  BrickedVolume(const Volume& volume, int edge, int levels = 1);
  // Bricks loaded on demand from a dataset's files (memory-mapped): a raw file, or a brick store
  // with its coarser levels. Every brick's value ranges are known here, so transfer-function
  // skipping and the cluster's planning know all bricks while memory holds only the loaded ones:
  // a raw file is read once for them; a brick store has them per chunk, and loading a brick
  // refines its ranges to its own voxels.
  static Result<std::unique_ptr<BrickedVolume>> open(const DatasetMeta& meta, int edge);
  static Result<std::unique_ptr<BrickedVolume>> open_raw(const std::string& path, const Dims& dims,
                                                         int bits, Vec3 spacing, int edge);
  ~BrickedVolume();
  BrickedVolume(const BrickedVolume&) = delete;
  BrickedVolume& operator=(const BrickedVolume&) = delete;

  // Bricks of an opened file come and go (not while a frame renders): load reads the brick's
  // voxels from the file, evict frees them. A volume built from memory has every brick resident.
  Status load(int brick);
  // For a process that will hold every brick of an opened file (of every level): their places in
  // one allocation of huge pages where the kernel allows, as a volume built from memory has.
  // Loads and installs then copy into them, and an evicted brick's memory stays. Sparse rays miss
  // the TLB far less (a brick on pages of its own made the MRI at 800x600, level 3, march 1.45x
  // as long). Before any brick is loaded.
  void keep_all();
  // Takes a brick's stored voxels (as voxels<T>() gives them) from elsewhere: another worker.
  Status install(int brick, const uint8_t* stored, size_t bytes);
  void evict(int brick);
  bool resident(int brick) const { return data_[brick] != nullptr; }
  size_t resident_bytes() const;
  size_t brick_bytes(const Brick& b) const {
    return size_t(b.stored[0]) * b.stored[1] * b.stored[2] * size_t(bits_ / 8);
  }

  // Multiresolution (thesis §8.1): level(0) is this volume; level(k) has about 1/2^k of its
  // voxels per axis (coarse voxel i on fine voxel 2^k i) and the same brick grid: brick b of
  // every level covers the same world box, with edge / 2^k cells. So levels() is 1 for a volume
  // of one brick or an odd edge.
  int levels() const { return 1 + int(coarser_.size()); }
  const BrickedVolume& level(int k) const { return k == 0 ? *this : *coarser_[k - 1]; }
  BrickedVolume& level(int k) { return k == 0 ? *this : *coarser_[k - 1]; }
  // Bumped when loading a brick changes the value ranges (a brick store's refinement).
  uint64_t ranges_version() const { return ranges_version_; }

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
  // Copies brick b's stored voxels into dst, voxel (x, y, z) from src[at(x, y, z)], and
  // records its value ranges; true if they changed.
  template <class T, class At>
  bool copy_brick(At at, Brick& b, const T* src, T* dst);
  bool copy_brick(Brick& b, uint8_t* dst);  // from the mapped file
  uint8_t* place(int brick);  // where a brick to be loaded goes: its place in block_, or new pages
  // The value ranges of the brick store's chunks over every brick and macrocell.
  void ranges_from_chunks(const std::vector<ValueRange>& chunks);
  // How many levels an edge allows: each level's bricks keep at least 4 cells.
  static int usable_levels(int edge, int wanted);

  Dims dims_{};
  Vec3 spacing_;
  int bits_ = 8;
  int value_max_ = 0;
  int edge_ = 0;
  Dims grid_{};
  std::vector<Brick> bricks_;
  std::vector<float> planes_[3];
  std::vector<ValueRange> macrocell_ranges_;
  std::vector<uint8_t*> data_;  // per brick, null when not resident
  // All bricks in one allocation: built from memory (no file_), or their places for bricks
  // loaded from file_ (keep_all).
  uint8_t* block_ = nullptr;
  MappedFile file_;             // the dataset file (opened), or nothing
  bool chunked_ = false;        // file_ holds chunks laid out by chunks_, else X-fastest voxels
  ChunkGrid chunks_;
  uint64_t ranges_version_ = 0;
  std::vector<std::unique_ptr<BrickedVolume>> coarser_;  // levels 1, 2, ...
};

// Brick edge (in cells) chosen from the L2 cache size: the largest multiple of 8 whose stored brick
// fills at most half of L2 (chapter 4 found 0.5-1x L2 best; the other half holds the lookup table,
// the tile and the rays). Reports the L2 size it used.
struct AutoBrick {
  int edge;
  long l2_bytes;
};
AutoBrick auto_brick_edge(int bits);
// A brick edge as an option gives it: a whole number 8..1024, else -1.
int brick_edge_option(const std::string& text);

// The L2 cache's size in bytes, from sysconf or sysfs (1 MiB where the machine does not say).
long l2_cache_bytes();

}  // namespace ra
