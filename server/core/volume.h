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
// What a meta.json (the format of ../shared/data: raw_file, dims, dtype, spacing_mm) says.
struct RawDataset {
  std::string name, raw_path;
  Dims dims{};
  int bits = 8;
  Vec3 spacing{1, 1, 1};
};
Result<RawDataset> read_meta(const std::string& meta_path);
Result<Volume> load_meta(const std::string& meta_path);
// Deterministic synthetic volumes, "KIND:N" or "KIND:XxYxZ", KIND one of
// blobs, sphere, cube, empty, ramp. Always 8-bit with unit spacing.
Result<Volume> make_synthetic(const std::string& spec);

}  // namespace ra
