#include "bricks.h"

#include <algorithm>
#include <charconv>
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

// A loaded brick has pages of its own, returned to the system when it is evicted: bricks come
// and go by the thousand in a worker, and a heap would keep the holes (a worker's memory must
// follow its budget).
size_t mapped_bytes(size_t bytes) { return (bytes + kSlack + 4095) / 4096 * 4096; }

uint8_t* allocate_brick(size_t bytes) {
  void* p = mmap(nullptr, mapped_bytes(bytes), PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS,
                 -1, 0);
  RA_CHECK(p != MAP_FAILED);
  return static_cast<uint8_t*>(p);
}

void free_brick(uint8_t* p, size_t bytes) { munmap(p, mapped_bytes(bytes)); }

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

// One allocation for every brick of the grid, aligned to 2 MiB and backed by huge pages where the
// kernel allows: a large volume otherwise misses the TLB on every sample of rays that stride
// through memory.
static uint8_t* allocate_block(const Brick& last, int bits) {
  const size_t bytes = (last.offset + size_t(last.stored[0]) * last.stored[1] * last.stored[2]) *
                       size_t(bits / 8);
  constexpr size_t kHuge = size_t(2) << 20;
  const size_t allocated = (bytes + kSlack + kHuge - 1) / kHuge * kHuge;
  void* p = std::aligned_alloc(kHuge, allocated);
  RA_CHECK(p != nullptr);
  madvise(p, allocated, MADV_HUGEPAGE);  // advice only: without huge pages all still works
  return static_cast<uint8_t*>(p);
}

BrickedVolume::BrickedVolume(const Volume& v, int edge, int levels)
    : BrickedVolume(v.dims, v.spacing, v.bits, edge) {
  block_ = allocate_block(bricks_.back(), bits_);
  const int nx = dims_[0], ny = dims_[1];
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t i = 0; i < bricks_.size(); ++i) {
    data_[i] = block_ + bricks_[i].offset * size_t(bits_ / 8);
    auto at = [&](int x, int y, int z) { return (int64_t(z) * ny + y) * nx + x; };
    if (bits_ == 8) copy_brick(at, bricks_[i], v.voxels<uint8_t>(), data_[i]);
    else
      copy_brick(at, bricks_[i], v.voxels<uint16_t>(), reinterpret_cast<uint16_t*>(data_[i]));
  }
  value_max_ = 0;
  for (const Brick& b : bricks_) value_max_ = std::max(value_max_, b.max);
  Volume coarse;
  for (int k = 1; k < usable_levels(edge_, levels); ++k) {
    coarse = downsample(k == 1 ? v : coarse);
    coarser_.push_back(std::make_unique<BrickedVolume>(coarse, edge_ >> k));
    RA_CHECK(coarser_.back()->grid() == grid_);
  }
}

int BrickedVolume::usable_levels(int edge, int wanted) {
  int n = 1;
  while (n < wanted && edge % (1 << n) == 0 && (edge >> n) >= 4) ++n;
  return n;
}

Result<std::unique_ptr<BrickedVolume>> BrickedVolume::open(const DatasetMeta& meta, int edge) {
  RA_CHECK(!meta.levels.empty());
  std::unique_ptr<BrickedVolume> top;
  for (size_t k = 0; k < meta.levels.size(); ++k) {
    const DatasetLevel& l = meta.levels[k];
    if (Status st = validate_dims(l.dims, meta.bits); !st.ok()) return st;
    std::unique_ptr<BrickedVolume> v(
        new BrickedVolume(l.dims, l.spacing, meta.bits, k == 0 ? edge : top->edge_ >> k));
    if (k > 0 && (k >= size_t(usable_levels(top->edge_, int(meta.levels.size()))) ||
                  v->grid_ != top->grid_))
      break;  // this edge cannot use the level
    const size_t bytes = size_t(meta.bits / 8);
    if (meta.chunk) {
      v->chunked_ = true;
      v->chunks_ = ChunkGrid(l.dims, meta.chunk);
      auto file = MappedFile::open(l.path, v->chunks_.voxels() * bytes);
      if (!file.ok()) return file.status();
      v->file_ = std::move(*file);
      const size_t count = size_t(v->chunks_.count[0]) * v->chunks_.count[1] * v->chunks_.count[2];
      auto ranges = MappedFile::open(l.ranges_path, count * sizeof(ValueRange));
      if (!ranges.ok()) return ranges.status();
      const auto* r = reinterpret_cast<const ValueRange*>(ranges->data());
      v->ranges_from_chunks(std::vector<ValueRange>(r, r + count));
    } else {
      auto file = MappedFile::open(l.path, size_t(l.dims[0]) * l.dims[1] * l.dims[2] * bytes);
      if (!file.ok()) return file.status();
      v->file_ = std::move(*file);
      // One pass for the value ranges; the voxels stay in the file until a brick is loaded.
#pragma omp parallel
      {
        std::vector<uint8_t> scratch;
#pragma omp for schedule(dynamic, 1)
        for (size_t i = 0; i < v->bricks_.size(); ++i) {
          scratch.resize(v->brick_bytes(v->bricks_[i]));
          v->copy_brick(v->bricks_[i], scratch.data());
        }
      }
    }
    for (const Brick& b : v->bricks_) v->value_max_ = std::max(v->value_max_, b.max);
    if (k == 0) top = std::move(v);
    else top->coarser_.push_back(std::move(v));
  }
  return top;
}

Result<std::unique_ptr<BrickedVolume>> BrickedVolume::open_raw(const std::string& path,
                                                               const Dims& dims, int bits,
                                                               Vec3 spacing, int edge) {
  if (Status st = validate_dims(dims, bits); !st.ok()) return st;
  DatasetMeta meta;
  meta.dims = dims;
  meta.bits = bits;
  meta.spacing = spacing;
  meta.levels.push_back({dims, spacing, path, ""});
  return open(meta, edge);
}

void BrickedVolume::ranges_from_chunks(const std::vector<ValueRange>& chunks) {
  // The union of the ranges of the chunks that cells [c0, c1) of each axis lie in.
  auto range = [&](const int c0[3], const int c1[3]) {
    const int s = chunks_.shift;
    ValueRange u{65535, 0};
    for (int z = c0[2] >> s; z <= (c1[2] - 1) >> s; ++z)
      for (int y = c0[1] >> s; y <= (c1[1] - 1) >> s; ++y)
        for (int x = c0[0] >> s; x <= (c1[0] - 1) >> s; ++x) {
          const ValueRange& r = chunks[(size_t(z) * chunks_.count[1] + y) * chunks_.count[0] + x];
          u = {std::min(u.min, r.min), std::max(u.max, r.max)};
        }
    return u;
  };
  for (Brick& b : bricks_) {
    int c0[3], c1[3];
    for (int a = 0; a < 3; ++a) c0[a] = b.lo[a], c1[a] = b.lo[a] + b.cells[a];
    ValueRange r = range(c0, c1);
    b.min = r.min, b.max = r.max;
    ValueRange* out = &macrocell_ranges_[b.macrocell_offset];
    for (int mz = 0; mz < b.macrocells[2]; ++mz)
      for (int my = 0; my < b.macrocells[1]; ++my)
        for (int mx = 0; mx < b.macrocells[0]; ++mx) {
          const int m[3] = {mx, my, mz};
          for (int a = 0; a < 3; ++a) {
            c0[a] = b.lo[a] + m[a] * kMacrocell;
            c1[a] = b.lo[a] + std::min((m[a] + 1) * kMacrocell, b.cells[a]);
          }
          *out++ = range(c0, c1);
        }
  }
}

BrickedVolume::~BrickedVolume() {
  if (block_) {
    std::free(block_);
  } else {
    for (const Brick& b : bricks_)
      if (data_[b.id]) free_brick(data_[b.id], brick_bytes(b));
  }
}

Status BrickedVolume::load(int brick) {
  if (brick < 0 || brick >= int(bricks_.size()))
    return Status::error("brick " + std::to_string(brick) + " is not in the volume");
  if (data_[brick]) return {};
  if (!file_.data()) return Status::error("brick " + std::to_string(brick) + " has no file to load from");
  uint8_t* p = place(brick);
  if (copy_brick(bricks_[brick], p)) ++ranges_version_;
  data_[brick] = p;
  return {};
}

Status BrickedVolume::install(int brick, const uint8_t* stored, size_t bytes) {
  if (brick < 0 || brick >= int(bricks_.size()))
    return Status::error("brick " + std::to_string(brick) + " is not in the volume");
  if (bytes != brick_bytes(bricks_[brick]))
    return Status::error("brick " + std::to_string(brick) + " arrived with " + std::to_string(bytes) +
                         " bytes, not " + std::to_string(brick_bytes(bricks_[brick])));
  if (block_ && !file_.data()) return {};  // built from memory: every brick is here already
  if (!data_[brick]) data_[brick] = place(brick);
  std::memcpy(data_[brick], stored, bytes);
  return {};
}

void BrickedVolume::evict(int brick) {
  if ((block_ && !file_.data()) || !data_[brick]) return;  // bricks built from memory stay
  if (!block_) free_brick(data_[brick], brick_bytes(bricks_[brick]));  // a kept place stays
  data_[brick] = nullptr;
}

void BrickedVolume::keep_all() {
  RA_CHECK(file_.data() && std::none_of(data_.begin(), data_.end(), [](auto* p) { return p; }));
  if (block_) return;
  block_ = allocate_block(bricks_.back(), bits_);
  for (auto& coarser : coarser_) coarser->keep_all();
}

uint8_t* BrickedVolume::place(int brick) {
  if (block_) return block_ + bricks_[brick].offset * size_t(bits_ / 8);
  return allocate_brick(brick_bytes(bricks_[brick]));
}

size_t BrickedVolume::resident_bytes() const {
  size_t n = 0;
  for (const Brick& b : bricks_)
    if (data_[b.id]) n += brick_bytes(b);
  return n;
}

bool BrickedVolume::copy_brick(Brick& b, uint8_t* dst) {
  const int nx = dims_[0], ny = dims_[1];
  auto raw = [&](int x, int y, int z) { return (int64_t(z) * ny + y) * nx + x; };
  auto chunked = [&](int x, int y, int z) { return chunks_.index(x, y, z); };
  const uint8_t* src = file_.data();
  if (bits_ == 8)
    return chunked_ ? copy_brick(chunked, b, src, dst) : copy_brick(raw, b, src, dst);
  const auto* src16 = reinterpret_cast<const uint16_t*>(src);
  auto* dst16 = reinterpret_cast<uint16_t*>(dst);
  return chunked_ ? copy_brick(chunked, b, src16, dst16) : copy_brick(raw, b, src16, dst16);
}

template <class T, class At>
bool BrickedVolume::copy_brick(At at, Brick& b, const T* src, T* dst_start) {
  const int nx = dims_[0], ny = dims_[1], nz = dims_[2];
  T* dst = dst_start;
  int lo_v = bits_ == 8 ? 255 : 65535, hi_v = 0;
  for (int z = 0; z < b.stored[2]; ++z) {
    int gz = std::clamp(b.lo[2] - 1 + z, 0, nz - 1);
    bool corner_z = z >= 1 && z <= b.cells[2] + 1;
    for (int y = 0; y < b.stored[1]; ++y) {
      int gy = std::clamp(b.lo[1] - 1 + y, 0, ny - 1);
      bool corner_zy = corner_z && y >= 1 && y <= b.cells[1] + 1;
      for (int x = 0; x < b.stored[0]; ++x) {
        int gx = std::clamp(b.lo[0] - 1 + x, 0, nx - 1);
        T value = src[at(gx, gy, gz)];
        *dst++ = value;
        if (corner_zy && x >= 1 && x <= b.cells[0] + 1) {
          lo_v = std::min<int>(lo_v, value);
          hi_v = std::max<int>(hi_v, value);
        }
      }
    }
  }
  bool changed = b.min != lo_v || b.max != hi_v;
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
        changed |= out->min != lo || out->max != hi;
        *out++ = {uint16_t(lo), uint16_t(hi)};
      }
  return changed;
}

Vec3 BrickedVolume::brick_lo_world(const Brick& b) const {
  return mul(Vec3{float(b.lo[0]), float(b.lo[1]), float(b.lo[2])}, spacing_);
}

Vec3 BrickedVolume::brick_hi_world(const Brick& b) const {
  return mul(Vec3{float(b.lo[0] + b.cells[0]), float(b.lo[1] + b.cells[1]),
                  float(b.lo[2] + b.cells[2])},
             spacing_);
}

long l2_cache_bytes() {
  static const long bytes = [] {
    long b = sysconf(_SC_LEVEL2_CACHE_SIZE);
    if (b > 0) return b;
    std::ifstream in("/sys/devices/system/cpu/cpu0/cache/index2/size");
    long kib = 0;
    if (in >> kib) return kib * 1024;
    return 1L << 20;  // a conservative guess
  }();
  return bytes;
}

AutoBrick auto_brick_edge(int bits) {
  long l2 = l2_cache_bytes();
  double voxels = double(l2) / 2 / (bits / 8);
  int edge = int(std::cbrt(voxels)) - 3;
  edge = std::max(8, edge / 8 * 8);
  return {edge, l2};
}

int brick_edge_option(const std::string& text) {
  int edge = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), edge);
  return ec == std::errc() && end == text.data() + text.size() && edge >= 8 && edge <= 1024 ? edge : -1;
}

}  // namespace ra
