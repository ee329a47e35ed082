// A regular grid of 8- or 16-bit voxels with voxel spacing. Voxel (i,j,k) has its centre at
// (i*sx, j*sy, k*sz) in world units; the grid is stored X fastest.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "status.h"
#include "vec.h"

namespace ra {

using Dims = std::array<int, 3>;

struct Volume {
  std::string name;
  Dims dims{0, 0, 0};
  Vec3 spacing{1, 1, 1};
  int bits = 8;                // 8 or 16
  std::vector<uint8_t> bytes;  // dims product * bits/8 bytes, X fastest, native byte order
  bool labels = false;         // a label map: the values are label ids (DatasetMeta::labels)

  int64_t voxel_count() const { return int64_t(dims[0]) * dims[1] * dims[2]; }
  int max_value() const { return bits == 8 ? 255 : 65535; }
  template <class T>
  const T* voxels() const { return reinterpret_cast<const T*>(bytes.data()); }
  template <class T>
  T* voxels() { return reinterpret_cast<T*>(bytes.data()); }
  // Largest voxel value present (the transfer-function table of a 16-bit volume spans 0..this).
  int value_max() const;
};

// Geometry of a volume in world units, shared by camera set-up and suites.
struct VolumeBox {
  Vec3 lo, hi;  // world positions of the first and last voxel centres
  Vec3 centre() const { return (lo + hi) * 0.5f; }
  float half_diagonal() const { return 0.5f * length(hi - lo); }
};
VolumeBox volume_box(const Dims& dims, Vec3 spacing);

// Checks dims and bits for sanity; the message names the problem.
Status validate_dims(const Dims& dims, int bits);

// Raw file with no header, X fastest, little-endian for 16-bit.
Result<Volume> load_raw(const std::string& path, const Dims& dims, int bits, Vec3 spacing);

// One resolution level of a dataset on disk.
struct DatasetLevel {
  Dims dims{};
  Vec3 spacing{1, 1, 1};
  std::string path;         // the voxels: a raw file (X fastest), or chunks (brick store)
  std::string ranges_path;  // brick store: the value range of every chunk
};
// What a dataset folder's meta.json says. Two layouts (server/ingest/FORMAT.md): a plain raw file
// (raw_file, dims, dtype, spacing_mm: the format of ../shared/data), one level; or the brick
// store that rendasunder-ingest writes, chunked, with coarser levels.
struct DatasetMeta {
  std::string name;
  Dims dims{};  // level 0
  int bits = 8;
  Vec3 spacing{1, 1, 1};
  int chunk = 0;  // chunk edge of the brick store; 0 for a plain raw file
  // A label map (segmentation): "kind": "labels", or a "labels" list of its ids (the form of
  // ../shared/data). Its values are ids, rendered with a label map's transfer function.
  bool labels = false;
  std::vector<DatasetLevel> levels;  // levels[0] is full resolution
};
Result<DatasetMeta> read_meta(const std::string& meta_path);
// Level 0 of a dataset, whole in memory.
Result<Volume> load_meta(const std::string& meta_path);

// A read-only memory map of a whole file, unmapped when dropped.
class MappedFile {
 public:
  MappedFile() = default;
  MappedFile(MappedFile&& o) noexcept : data_(o.data_), bytes_(o.bytes_) { o.data_ = nullptr; }
  MappedFile& operator=(MappedFile&& o) noexcept;
  ~MappedFile();
  const uint8_t* data() const { return data_; }
  size_t bytes() const { return bytes_; }
  // The file must have exactly `bytes` bytes; the message says what it has.
  static Result<MappedFile> open(const std::string& path, size_t bytes);

 private:
  const uint8_t* data_ = nullptr;
  size_t bytes_ = 0;
};

// Where voxel (x, y, z) sits in a brick store's chunk file: chunks of 2^shift voxels per edge,
// X fastest, each X fastest inside.
struct ChunkGrid {
  int shift = 0;
  Dims count{};  // chunks per axis

  ChunkGrid() = default;
  ChunkGrid(const Dims& dims, int chunk);
  size_t voxels() const { return size_t(count[0]) * count[1] * count[2] << (3 * shift); }
  size_t chunk_of(int x, int y, int z) const {
    return (size_t(z >> shift) * count[1] + size_t(y >> shift)) * count[0] + size_t(x >> shift);
  }
  size_t index(int x, int y, int z) const {
    const int m = (1 << shift) - 1;
    return (chunk_of(x, y, z) << (3 * shift)) +
           ((((size_t(z & m) << shift) | size_t(y & m)) << shift) | size_t(x & m));
  }
};
// Level 0 of a brick store, whole in memory.
Result<Volume> load_chunks(const std::string& path, const Dims& dims, int bits, Vec3 spacing,
                           int chunk);

// The next coarser level (server/ingest/FORMAT.md): dims ceil((n - 1) / 2) + 1, coarse voxel i
// on fine voxel 2i, filtered (1, 2, 1) / 4 along each axis and rounded once; spacing doubles.
Volume downsample(const Volume& v);
Dims coarser_dims(const Dims& d);

// Deterministic synthetic volumes, "KIND:N" or "KIND:XxYxZ", KIND one of
// blobs, sphere, cube, empty, ramp, labels. Always 8-bit with unit spacing. labels is a label
// map: cube's box split at its middle x into ids 1 (low x) and 2, and a ball of id 3 inside 1.
Result<Volume> make_synthetic(const std::string& spec);

}  // namespace ra
