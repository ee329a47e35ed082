#include "bricks.h"

#include <algorithm>
#include <cmath>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

namespace ra {

namespace {

constexpr size_t kSlack = 64;  // bytes readable past a brick's last voxel

uint8_t* allocate_brick(size_t bytes) {
  void* p = std::aligned_alloc(64, (bytes + kSlack + 63) / 64 * 64);
  RA_CHECK(p != nullptr);
  return static_cast<uint8_t*>(p);
}

}  // namespace

BrickedVolume::BrickedVolume(const Dims& dims, Vec3 spacing, int bits, int edge)
    : dims_(dims), spacing_(spacing), bits_(bits) {
  int max_cells = std::max({dims_[0], dims_[1], dims_[2]}) - 1;
  edge_ = (edge <= 0 || edge > max_cells) ? max_cells : edge;
  for (int a = 0; a < 3; ++a) {
    int cells = dims_[a] - 1;
    grid_[a] = (cells + edge_ - 1) / edge_;
    planes_[a].resize(grid_[a] + 1);
    for (int i = 0; i < grid_[a]; ++i) planes_[a][i] = float(i * edge_);
    planes_[a][grid_[a]] = float(cells);
  }
  size_t voxels = 0, macrocell_count = 0;
  for (int bz = 0; bz < grid_[2]; ++bz)
    for (int by = 0; by < grid_[1]; ++by)
      for (int bx = 0; bx < grid_[0]; ++bx) {
        Brick b;
        b.id = int(bricks_.size());
        b.index = {bx, by, bz};
        for (int a = 0; a < 3; ++a) {
          b.lo[a] = b.index[a] * edge_;
          b.cells[a] = std::min(edge_, dims_[a] - 1 - b.lo[a]);
          b.stored[a] = b.cells[a] + 3;
        }
        b.offset = voxels;
        voxels += size_t(b.stored[0]) * b.stored[1] * b.stored[2];
        for (int a = 0; a < 3; ++a) b.macrocells[a] = (b.cells[a] + kMacrocell - 1) / kMacrocell;
        b.macrocell_offset = macrocell_count;
        macrocell_count += size_t(b.macrocells[0]) * b.macrocells[1] * b.macrocells[2];
        bricks_.push_back(b);
      }
  macrocell_ranges_.resize(macrocell_count);
  data_.assign(bricks_.size(), nullptr);
}

BrickedVolume::BrickedVolume(const Volume& v, int edge)
    : BrickedVolume(v.dims, v.spacing, v.bits, edge) {
  const Brick& last = bricks_.back();
  size_t bytes = (last.offset + size_t(last.stored[0]) * last.stored[1] * last.stored[2]) *
                 size_t(bits_ / 8);
  // One allocation, aligned to 2 MiB and backed by huge pages where the kernel allows: a large
  // volume otherwise misses the TLB on every sample of rays that stride through memory.
  constexpr size_t kHuge = size_t(2) << 20;
  size_t allocated = (bytes + kSlack + kHuge - 1) / kHuge * kHuge;
  void* p = std::aligned_alloc(kHuge, allocated);
  RA_CHECK(p != nullptr);
  madvise(p, allocated, MADV_HUGEPAGE);  // advice only: without huge pages all still works
  block_ = static_cast<uint8_t*>(p);
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t i = 0; i < bricks_.size(); ++i) {
    data_[i] = block_ + bricks_[i].offset * size_t(bits_ / 8);
    copy_brick(v.bytes.data(), bricks_[i], data_[i]);
  }
  value_max_ = 0;
  for (const Brick& b : bricks_) value_max_ = std::max(value_max_, b.max);
}

Result<std::unique_ptr<BrickedVolume>> BrickedVolume::open_raw(const std::string& path,
                                                               const Dims& dims, int bits,
                                                               Vec3 spacing, int edge) {
  if (Status st = validate_dims(dims, bits); !st.ok()) return st;
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return Status::error("cannot open volume file '" + path + "': " + std::strerror(errno));
  struct stat info {};
  size_t expected = size_t(dims[0]) * dims[1] * dims[2] * size_t(bits / 8);
  if (fstat(fd, &info) != 0 || size_t(info.st_size) != expected) {
    ::close(fd);
    return Status::error("volume file '" + path + "' has " + std::to_string(info.st_size) +
                         " bytes but its dims need " + std::to_string(expected));
  }
  void* m = mmap(nullptr, expected, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED)
    return Status::error("cannot map volume file '" + path + "': " + std::strerror(errno));
  std::unique_ptr<BrickedVolume> v(new BrickedVolume(dims, spacing, bits, edge));
  v->mapped_ = static_cast<const uint8_t*>(m);
  v->mapped_bytes_ = expected;
  // One pass for the value ranges; the voxels stay in the file until a brick is loaded.
#pragma omp parallel
  {
    std::vector<uint8_t> scratch;
#pragma omp for schedule(dynamic, 1)
    for (size_t i = 0; i < v->bricks_.size(); ++i) {
      scratch.resize(v->brick_bytes(v->bricks_[i]));
      v->copy_brick(v->mapped_, v->bricks_[i], scratch.data());
    }
  }
  for (const Brick& b : v->bricks_) v->value_max_ = std::max(v->value_max_, b.max);
  return v;
}

BrickedVolume::~BrickedVolume() {
  if (block_) {
    std::free(block_);
  } else {
    for (uint8_t* p : data_) std::free(p);
  }
  if (mapped_) munmap(const_cast<uint8_t*>(mapped_), mapped_bytes_);
}

Status BrickedVolume::load(int brick) {
  if (brick < 0 || brick >= int(bricks_.size()))
    return Status::error("brick " + std::to_string(brick) + " is not in the volume");
  if (data_[brick]) return {};
  if (!mapped_) return Status::error("brick " + std::to_string(brick) + " has no file to load from");
  uint8_t* p = allocate_brick(brick_bytes(bricks_[brick]));
  copy_brick(mapped_, bricks_[brick], p);
  data_[brick] = p;
  return {};
}

Status BrickedVolume::install(int brick, const uint8_t* stored, size_t bytes) {
  if (brick < 0 || brick >= int(bricks_.size()))
    return Status::error("brick " + std::to_string(brick) + " is not in the volume");
  if (bytes != brick_bytes(bricks_[brick]))
    return Status::error("brick " + std::to_string(brick) + " arrived with " + std::to_string(bytes) +
                         " bytes, not " + std::to_string(brick_bytes(bricks_[brick])));
  if (block_) return {};  // every brick is here already
  if (!data_[brick]) data_[brick] = allocate_brick(bytes);
  std::memcpy(data_[brick], stored, bytes);
  return {};
}

void BrickedVolume::evict(int brick) {
  if (block_ || !data_[brick]) return;  // bricks built from memory stay
  std::free(data_[brick]);
  data_[brick] = nullptr;
}

size_t BrickedVolume::resident_bytes() const {
  size_t n = 0;
  for (const Brick& b : bricks_)
    if (data_[b.id]) n += brick_bytes(b);
  return n;
}

void BrickedVolume::copy_brick(const uint8_t* grid, Brick& b, uint8_t* dst) {
  if (bits_ == 8) copy_brick<uint8_t>(grid, b, dst);
  else
    copy_brick<uint16_t>(reinterpret_cast<const uint16_t*>(grid), b,
                         reinterpret_cast<uint16_t*>(dst));
}

template <class T>
void BrickedVolume::copy_brick(const T* src, Brick& b, T* dst_start) {
  const int nx = dims_[0], ny = dims_[1], nz = dims_[2];
  T* dst = dst_start;
  int lo_v = bits_ == 8 ? 255 : 65535, hi_v = 0;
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
  const T* vox = dst_start;
  const int sx = b.stored[0], sxy = b.stored[0] * b.stored[1];
  ValueRange* out = &macrocell_ranges_[b.macrocell_offset];
  for (int mz = 0; mz < b.macrocells[2]; ++mz)
    for (int my = 0; my < b.macrocells[1]; ++my)
      for (int mx = 0; mx < b.macrocells[0]; ++mx) {
        int lo = bits_ == 8 ? 255 : 65535, hi = 0;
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
