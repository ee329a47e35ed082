#include "bricks.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sys/mman.h>
#include <unistd.h>

namespace ra {

BrickedVolume::BrickedVolume(const Volume& v, int edge)
    : dims_(v.dims), spacing_(v.spacing), bits_(v.bits) {
  int max_cells = std::max({dims_[0], dims_[1], dims_[2]}) - 1;
  edge_ = (edge <= 0 || edge > max_cells) ? max_cells : edge;
  for (int a = 0; a < 3; ++a) {
    int cells = dims_[a] - 1;
    grid_[a] = (cells + edge_ - 1) / edge_;
    planes_[a].resize(grid_[a] + 1);
    for (int i = 0; i < grid_[a]; ++i) planes_[a][i] = float(i * edge_);
    planes_[a][grid_[a]] = float(cells);
  }
  size_t macrocell_count = 0;
  for (int bz = 0; bz < grid_[2]; ++bz)
    for (int by = 0; by < grid_[1]; ++by)
      for (int bx = 0; bx < grid_[0]; ++bx) {
        Brick b;
        b.index = {bx, by, bz};
        for (int a = 0; a < 3; ++a) {
          b.lo[a] = b.index[a] * edge_;
          b.cells[a] = std::min(edge_, dims_[a] - 1 - b.lo[a]);
          b.stored[a] = b.cells[a] + 3;
        }
        b.offset = voxels_;
        voxels_ += size_t(b.stored[0]) * b.stored[1] * b.stored[2];
        for (int a = 0; a < 3; ++a) b.macrocells[a] = (b.cells[a] + kMacrocell - 1) / kMacrocell;
        b.macrocell_offset = macrocell_count;
        macrocell_count += size_t(b.macrocells[0]) * b.macrocells[1] * b.macrocells[2];
        bricks_.push_back(b);
      }
  macrocell_ranges_.resize(macrocell_count);
  size_t bytes = voxels_ * size_t(bits_ / 8);
  // Aligned to 2 MiB and backed by huge pages where the kernel allows: a large volume otherwise
  // misses the TLB on every sample of rays that stride through memory. A cache line of slack
  // follows the last voxel: the packet kernel's 32-bit gathers read up to 3 bytes past a voxel.
  constexpr size_t kHuge = size_t(2) << 20;
  size_t allocated = (bytes + 64 + kHuge - 1) / kHuge * kHuge;
  void* p = std::aligned_alloc(kHuge, allocated);
  RA_CHECK(p != nullptr);
  madvise(p, allocated, MADV_HUGEPAGE);  // advice only: without huge pages all still works
  storage_ = {static_cast<uint8_t*>(p), [](uint8_t* q) { std::free(q); }};
  if (bits_ == 8) copy_bricks<uint8_t>(v);
  else copy_bricks<uint16_t>(v);
  value_max_ = 0;
  for (const Brick& b : bricks_) value_max_ = std::max(value_max_, b.max);
}

template <class T>
void BrickedVolume::copy_bricks(const Volume& v) {
  const T* src = v.voxels<T>();
  const int nx = dims_[0], ny = dims_[1], nz = dims_[2];
  T* dst_all = reinterpret_cast<T*>(storage_.get());
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t i = 0; i < bricks_.size(); ++i) {
    Brick& b = bricks_[i];
    T* dst = dst_all + b.offset;
    int lo_v = v.max_value(), hi_v = 0;
    for (int z = 0; z < b.stored[2]; ++z) {
      int gz = std::clamp(b.lo[2] - 1 + z, 0, nz - 1);
      bool corner_z = z >= 1 && z <= b.cells[2] + 1;
      for (int y = 0; y < b.stored[1]; ++y) {
        int gy = std::clamp(b.lo[1] - 1 + y, 0, ny - 1);
        bool corner_zy = corner_z && y >= 1 && y <= b.cells[1] + 1;
        const T* row = src + (int64_t(gz) * ny + gy) * nx;
        for (int x = 0; x < b.stored[0]; ++x) {
          int gx = std::clamp(b.lo[0] - 1 + x, 0, nx - 1);
          T value = row[gx];
          *dst++ = value;
          if (corner_zy && x >= 1 && x <= b.cells[0] + 1) {
            lo_v = std::min<int>(lo_v, value);
            hi_v = std::max<int>(hi_v, value);
          }
        }
      }
    }
    b.min = lo_v;
    b.max = hi_v;
    // Macrocell ranges over their corner voxels (stored index = cell index + 1).
    const T* vox = dst_all + b.offset;
    const int sx = b.stored[0], sxy = b.stored[0] * b.stored[1];
    ValueRange* out = &macrocell_ranges_[b.macrocell_offset];
    for (int mz = 0; mz < b.macrocells[2]; ++mz)
      for (int my = 0; my < b.macrocells[1]; ++my)
        for (int mx = 0; mx < b.macrocells[0]; ++mx) {
          int lo = v.max_value(), hi = 0;
          const int m[3] = {mx, my, mz};
          int from[3], to[3];
          for (int a = 0; a < 3; ++a) {
            from[a] = 1 + m[a] * kMacrocell;
            to[a] = 1 + std::min((m[a] + 1) * kMacrocell, b.cells[a]);
          }
          for (int z = from[2]; z <= to[2]; ++z)
            for (int y = from[1]; y <= to[1]; ++y)
              for (int x = from[0]; x <= to[0]; ++x) {
                int value = vox[x + sx * y + sxy * z];
                lo = std::min(lo, value);
                hi = std::max(hi, value);
              }
          *out++ = {uint16_t(lo), uint16_t(hi)};
        }
  }
}

Vec3 BrickedVolume::brick_lo_world(const Brick& b) const {
  return mul(Vec3{float(b.lo[0]), float(b.lo[1]), float(b.lo[2])}, spacing_);
}

Vec3 BrickedVolume::brick_hi_world(const Brick& b) const {
  return mul(Vec3{float(b.lo[0] + b.cells[0]), float(b.lo[1] + b.cells[1]),
                  float(b.lo[2] + b.cells[2])},
             spacing_);
}

static long l2_cache_bytes() {
  long l2 = sysconf(_SC_LEVEL2_CACHE_SIZE);
  if (l2 > 0) return l2;
  std::ifstream in("/sys/devices/system/cpu/cpu0/cache/index2/size");
  long kib = 0;
  if (in >> kib) return kib * 1024;
  return 1 << 20;  // a conservative guess when the machine will not say
}

AutoBrick auto_brick_edge(int bits) {
  long l2 = l2_cache_bytes();
  double voxels = double(l2) / 2 / (bits / 8);
  int edge = int(std::cbrt(voxels)) - 3;
  edge = std::max(8, edge / 8 * 8);
  return {edge, l2};
}

}  // namespace ra
