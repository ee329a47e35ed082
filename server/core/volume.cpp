#include "volume.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <bit>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

namespace ra {
namespace {

constexpr int kMaxDim = 1 << 15;
constexpr int64_t kMaxVoxels = int64_t(1) << 36;  // 64 Gi voxels: far beyond any machine we run on

std::string dims_text(const Dims& d) {
  return std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]);
}

Status validate_spacing(Vec3 s) {
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(s[a]) || s[a] <= 0)
      return Status::error("spacing must be three positive finite numbers");
  return {};
}

// Splits "KIND:N" or "KIND:XxYxZ".
Result<std::pair<std::string, Dims>> parse_synthetic(const std::string& spec) {
  auto colon = spec.find(':');
  if (colon == std::string::npos)
    return Status::error("synthetic volume '" + spec + "' must be KIND:N or KIND:XxYxZ");
  std::string kind = spec.substr(0, colon), size = spec.substr(colon + 1);
  Dims d{};
  int n = 0;
  size_t pos = 0;
  for (int a = 0; a < 3; ++a) {
    size_t end = size.find('x', pos);
    std::string part = size.substr(pos, end == std::string::npos ? std::string::npos : end - pos);
    char* stop = nullptr;
    long v = std::strtol(part.c_str(), &stop, 10);
    if (part.empty() || *stop != '\0' || v <= 0 || v > kMaxDim)
      return Status::error("synthetic volume size '" + size + "' is not N or XxYxZ with 1 <= N <= " +
                           std::to_string(kMaxDim));
    d[a] = int(v);
    ++n;
    if (end == std::string::npos) break;
    pos = end + 1;
  }
  if (n == 1) d = {d[0], d[0], d[0]};
  else if (n != 3) return Status::error("synthetic volume size '" + size + "' must be N or XxYxZ");
  return std::pair{kind, d};
}

// A small deterministic generator (SplitMix64) so synthetic volumes are the same everywhere.
struct SplitMix {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  }
  float uniform() { return float(next() >> 40) / float(1 << 24); }
};

// Sum of separable Gaussian blobs: each blob is gx(x) gy(y) gz(z), so a voxel costs one
// multiply-add per blob and a 1 GiB volume is made in seconds.
void fill_blobs(Volume& v) {
  constexpr int kBlobs = 12;
  SplitMix rng{12345};
  struct Blob { float amp; std::vector<float> g[3]; };
  std::vector<Blob> blobs(kBlobs);
  for (auto& b : blobs) {
    b.amp = 0.35f + 0.65f * rng.uniform();
    float sigma = 0.05f + 0.10f * rng.uniform();
    for (int a = 0; a < 3; ++a) {
      float c = 0.2f + 0.6f * rng.uniform();
      int n = v.dims[a];
      b.g[a].resize(n);
      for (int i = 0; i < n; ++i) {
        float u = (float(i) / float(std::max(n - 1, 1)) - c) / sigma;
        b.g[a][i] = std::exp(-0.5f * u * u);
      }
    }
  }
  const int nx = v.dims[0], ny = v.dims[1], nz = v.dims[2];
  uint8_t* out = v.voxels<uint8_t>();
#pragma omp parallel for schedule(dynamic, 1)
  for (int z = 0; z < nz; ++z) {
    std::vector<float> row(nx);
    for (int y = 0; y < ny; ++y) {
      std::fill(row.begin(), row.end(), 0.f);
      for (const auto& b : blobs) {
        float wyz = b.amp * b.g[1][y] * b.g[2][z];
        if (wyz < 1e-4f) continue;
        const float* gx = b.g[0].data();
        for (int x = 0; x < nx; ++x) row[x] += wyz * gx[x];
      }
      uint8_t* dst = out + (int64_t(z) * ny + y) * nx;
      for (int x = 0; x < nx; ++x) dst[x] = uint8_t(std::min(255.f, 255.f * row[x] + 0.5f));
    }
  }
}

template <class F>
void fill_by_position(Volume& v, F value_at) {
  const int nx = v.dims[0], ny = v.dims[1], nz = v.dims[2];
  uint8_t* out = v.voxels<uint8_t>();
#pragma omp parallel for
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) out[(int64_t(z) * ny + y) * nx + x] = value_at(x, y, z);
}

}  // namespace

int Volume::value_max() const {
  int64_t n = voxel_count();
  if (bits == 8) {
    const uint8_t* p = voxels<uint8_t>();
    return n ? *std::max_element(p, p + n) : 0;
  }
  const uint16_t* p = voxels<uint16_t>();
  return n ? *std::max_element(p, p + n) : 0;
}

VolumeBox volume_box(const Dims& dims, Vec3 spacing) {
  Vec3 last{float(dims[0] - 1), float(dims[1] - 1), float(dims[2] - 1)};
  return {{0, 0, 0}, mul(last, spacing)};
}

Status validate_dims(const Dims& dims, int bits) {
  if (bits != 8 && bits != 16)
    return Status::error("bits must be 8 or 16, not " + std::to_string(bits));
  for (int a = 0; a < 3; ++a)
    if (dims[a] < 2 || dims[a] > kMaxDim)
      return Status::error("dims " + dims_text(dims) + ": each must be between 2 and " +
                           std::to_string(kMaxDim));
  if (int64_t(dims[0]) * dims[1] * dims[2] > kMaxVoxels)
    return Status::error("dims " + dims_text(dims) + " exceed the limit of 2^36 voxels");
  return {};
}

Result<Volume> load_raw(const std::string& path, const Dims& dims, int bits, Vec3 spacing) {
  if (Status s = validate_dims(dims, bits); !s.ok()) return s;
  if (Status s = validate_spacing(spacing); !s.ok()) return s;
  std::error_code ec;
  auto file_size = std::filesystem::file_size(path, ec);
  if (ec) return Status::error("cannot read volume file '" + path + "': " + ec.message());
  Volume v;
  v.name = std::filesystem::path(path).stem().string();
  v.dims = dims;
  v.bits = bits;
  v.spacing = spacing;
  uint64_t expected = uint64_t(v.voxel_count()) * uint64_t(bits / 8);
  if (file_size != expected)
    return Status::error("volume file '" + path + "' has " + std::to_string(file_size) +
                         " bytes but dims " + dims_text(dims) + " at " + std::to_string(bits) +
                         " bits need " + std::to_string(expected) +
                         (file_size < expected ? " (truncated?)" : " (wrong dims?)"));
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::error("cannot open volume file '" + path + "': " + std::strerror(errno));
  v.bytes.resize(expected);
  in.read(reinterpret_cast<char*>(v.bytes.data()), std::streamsize(expected));
  if (!in) return Status::error("short read from volume file '" + path + "'");
  if (bits == 16 && std::endian::native != std::endian::little) {
    uint16_t* p = v.voxels<uint16_t>();
    for (int64_t i = 0; i < v.voxel_count(); ++i) p[i] = uint16_t((p[i] >> 8) | (p[i] << 8));
  }
  return v;
}

namespace {

using Json = nlohmann::json;

Result<Dims> json_dims(const Json& j, const char* key) {
  if (!j.contains(key) || !j[key].is_array() || j[key].size() != 3)
    return Status::error(std::string("'") + key + "' must be an array of 3 integers");
  Dims dims{};
  for (int a = 0; a < 3; ++a) {
    if (!j[key][a].is_number_integer())
      return Status::error(std::string("'") + key + "' must be an array of 3 integers");
    dims[a] = int(std::clamp<int64_t>(j[key][a].get<int64_t>(), -1, int64_t(kMaxDim) + 1));
  }
  return dims;
}

Result<Vec3> json_spacing(const Json& j) {
  Vec3 spacing{1, 1, 1};
  const char* key = j.contains("spacing_mm") ? "spacing_mm" : "spacing";
  if (!j.contains(key)) return spacing;
  const auto& s = j[key];
  if (!s.is_array() || s.size() != 3) return Status::error(std::string("'") + key + "' must be 3 numbers");
  for (int a = 0; a < 3; ++a) {
    if (!s[a].is_number()) return Status::error(std::string("'") + key + "' must be 3 numbers");
    spacing[a] = s[a].get<float>();
  }
  if (Status st = validate_spacing(spacing); !st.ok()) return st;
  return spacing;
}

Result<std::string> json_file(const Json& j, const char* key, const std::filesystem::path& dir) {
  if (!j.contains(key) || !j[key].is_string()) return Status::error(std::string("missing string '") + key + "'");
  std::string name = j[key].get<std::string>();
  if (name.empty() || name.find('/') != std::string::npos || name == "..")
    return Status::error(std::string("'") + key + "' must name a file in the dataset folder");
  return (dir / name).string();
}

// The brick store's levels: each as the format says, and each coarser than the one before.
Status read_store_levels(const Json& j, const std::filesystem::path& dir, DatasetMeta& d) {
  if (!j.contains("chunk") || !j["chunk"].is_number_integer()) return Status::error("missing integer 'chunk'");
  int64_t chunk = j["chunk"].get<int64_t>();
  if (chunk < 2 || chunk > 1024 || (chunk & (chunk - 1)))
    return Status::error("'chunk' must be a power of two between 2 and 1024");
  d.chunk = int(chunk);
  if (!j.contains("levels") || !j["levels"].is_array() || j["levels"].empty())
    return Status::error("'levels' must be a non-empty array");
  for (size_t k = 0; k < j["levels"].size(); ++k) {
    const Json& l = j["levels"][k];
    auto where = [&](const std::string& what) {
      return Status::error("level " + std::to_string(k) + ": " + what);
    };
    if (!l.is_object()) return where("not an object");
    DatasetLevel level;
    auto dims = json_dims(l, "dims");
    if (!dims.ok()) return where(dims.message());
    level.dims = *dims;
    auto spacing = json_spacing(l);
    if (!spacing.ok()) return where(spacing.message());
    level.spacing = *spacing;
    auto file = json_file(l, "file", dir);
    if (!file.ok()) return where(file.message());
    level.path = *file;
    auto ranges = json_file(l, "ranges", dir);
    if (!ranges.ok()) return where(ranges.message());
    level.ranges_path = *ranges;
    Dims want = k == 0 ? d.dims : coarser_dims(d.levels.back().dims);
    if (level.dims != want)
      return where("dims " + dims_text(level.dims) + " should be " + dims_text(want));
    d.levels.push_back(level);
  }
  return {};
}

}  // namespace

Result<DatasetMeta> read_meta(const std::string& meta_path) {
  std::ifstream in(meta_path);
  if (!in) return Status::error("cannot open meta file '" + meta_path + "': " + std::strerror(errno));
  Json j = Json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object())
    return Status::error("meta file '" + meta_path + "' is not a JSON object");
  auto bad = [&](const std::string& what) {
    return Status::error("meta file '" + meta_path + "': " + what);
  };
  const std::filesystem::path dir = std::filesystem::path(meta_path).parent_path();
  DatasetMeta d;
  auto dims = json_dims(j, "dims");
  if (!dims.ok()) return bad(dims.message());
  d.dims = *dims;
  if (j.contains("dtype")) {
    std::string t = j["dtype"].is_string() ? j["dtype"].get<std::string>() : "";
    if (t == "uint8") d.bits = 8;
    else if (t == "uint16") d.bits = 16;
    else return bad("unsupported dtype '" + t + "' (uint8 or uint16)");
  }
  auto spacing = json_spacing(j);
  if (!spacing.ok()) return bad(spacing.message());
  d.spacing = *spacing;
  d.name = j.contains("name") && j["name"].is_string() ? j["name"].get<std::string>()
                                                       : dir.filename().string();
  if (Status st = validate_dims(d.dims, d.bits); !st.ok()) return bad(st.message());
  d.labels = (j.contains("kind") && j["kind"] == "labels") ||
             (j.contains("labels") && j["labels"].is_array());
  if (j.contains("format")) {
    if (!j["format"].is_string() || j["format"].get<std::string>() != "rendasunder-store/1")
      return bad("unknown format (this build reads rendasunder-store/1)");
    if (Status st = read_store_levels(j, dir, d); !st.ok()) return bad(st.message());
    return d;
  }
  if (!j.contains("raw_file") || !j["raw_file"].is_string()) return bad("missing string 'raw_file'");
  d.levels.push_back({d.dims, d.spacing, (dir / j["raw_file"].get<std::string>()).string(), ""});
  return d;
}

Result<Volume> load_meta(const std::string& meta_path) {
  auto d = read_meta(meta_path);
  if (!d.ok()) return d.status();
  Result<Volume> v = d->chunk ? load_chunks(d->levels[0].path, d->dims, d->bits, d->spacing, d->chunk)
                              : load_raw(d->levels[0].path, d->dims, d->bits, d->spacing);
  if (!v.ok()) return Status::error("meta file '" + meta_path + "': " + v.message());
  v->name = d->name;
  v->labels = d->labels;
  return v;
}

MappedFile& MappedFile::operator=(MappedFile&& o) noexcept {
  std::swap(data_, o.data_);
  std::swap(bytes_, o.bytes_);
  return *this;
}

MappedFile::~MappedFile() {
  if (data_) munmap(const_cast<uint8_t*>(data_), bytes_);
}

Result<MappedFile> MappedFile::open(const std::string& path, size_t bytes) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return Status::error("cannot open volume file '" + path + "': " + std::strerror(errno));
  struct stat info {};
  if (fstat(fd, &info) != 0 || size_t(info.st_size) != bytes) {
    ::close(fd);
    return Status::error("volume file '" + path + "' has " + std::to_string(info.st_size) +
                         " bytes but its dims need " + std::to_string(bytes) +
                         (size_t(info.st_size) < bytes ? " (truncated?)" : " (wrong dims?)"));
  }
  void* m = mmap(nullptr, bytes, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED)
    return Status::error("cannot map volume file '" + path + "': " + std::strerror(errno));
  MappedFile f;
  f.data_ = static_cast<const uint8_t*>(m);
  f.bytes_ = bytes;
  return f;
}

ChunkGrid::ChunkGrid(const Dims& dims, int chunk) : shift(std::countr_zero(unsigned(chunk))) {
  for (int a = 0; a < 3; ++a) count[a] = (dims[a] + chunk - 1) / chunk;
}

Result<Volume> load_chunks(const std::string& path, const Dims& dims, int bits, Vec3 spacing,
                           int chunk) {
  const ChunkGrid g(dims, chunk);
  auto file = MappedFile::open(path, g.voxels() * size_t(bits / 8));
  if (!file.ok()) return file.status();
  Volume v;
  v.dims = dims;
  v.bits = bits;
  v.spacing = spacing;
  v.bytes.resize(size_t(v.voxel_count()) * size_t(bits / 8));
  auto copy = [&]<class T>(const T* src, T* dst) {
#pragma omp parallel for schedule(dynamic, 1)
    for (int z = 0; z < dims[2]; ++z)
      for (int y = 0; y < dims[1]; ++y)
        for (int x = 0; x < dims[0]; ++x)
          dst[(int64_t(z) * dims[1] + y) * dims[0] + x] = src[g.index(x, y, z)];
  };
  if (bits == 8) copy(file->data(), v.voxels<uint8_t>());
  else copy(reinterpret_cast<const uint16_t*>(file->data()), v.voxels<uint16_t>());
  return v;
}

Dims coarser_dims(const Dims& d) {
  // ceil((n - 1) / 2) + 1 = floor(n / 2) + 1
  return {d[0] / 2 + 1, d[1] / 2 + 1, d[2] / 2 + 1};
}

namespace {

// One axis of the (1, 2, 1) / 4 filter with decimation: out[i] from in[2i-1], in[2i], in[2i+1],
// indices clamped to [0, n).
inline float tent(const float* in, int n, int i, int stride) {
  int c = 2 * i, l = std::max(c - 1, 0), r = std::min(c + 1, n - 1);
  c = std::min(c, n - 1);
  return 0.25f * in[l * stride] + 0.5f * in[c * stride] + 0.25f * in[r * stride];
}

template <class T>
void downsample_into(const Volume& v, Volume& out) {
  const int nx = v.dims[0], ny = v.dims[1], nz = v.dims[2];
  const int mx = out.dims[0], my = out.dims[1], mz = out.dims[2];
  const T* src = v.voxels<T>();
  T* dst = out.voxels<T>();
#pragma omp parallel
  {
    // Per output slice: its three input slices reduced in x and y, then combined in z.
    std::vector<float> row(nx), xs(size_t(mx) * ny), plane[3];
    for (auto& p : plane) p.resize(size_t(mx) * my);
#pragma omp for schedule(dynamic, 1)
    for (int k = 0; k < mz; ++k) {
      const int zs[3] = {std::max(2 * k - 1, 0), std::min(2 * k, nz - 1), std::min(2 * k + 1, nz - 1)};
      for (int s = 0; s < 3; ++s) {
        for (int y = 0; y < ny; ++y) {
          const T* in = src + (int64_t(zs[s]) * ny + y) * nx;
          for (int x = 0; x < nx; ++x) row[x] = float(in[x]);
          for (int i = 0; i < mx; ++i) xs[size_t(y) * mx + i] = tent(row.data(), nx, i, 1);
        }
        for (int j = 0; j < my; ++j)
          for (int i = 0; i < mx; ++i)
            plane[s][size_t(j) * mx + i] = tent(xs.data() + i, ny, j, mx);
      }
      T* o = dst + int64_t(k) * mx * my;
      for (size_t p = 0; p < size_t(mx) * my; ++p)
        o[p] = T(std::floor(0.25f * plane[0][p] + 0.5f * plane[1][p] + 0.25f * plane[2][p] + 0.5f));
    }
  }
}

}  // namespace

Volume downsample(const Volume& v) {
  Volume out;
  out.name = v.name;
  out.dims = coarser_dims(v.dims);
  out.bits = v.bits;
  out.spacing = v.spacing * 2.f;
  out.bytes.resize(size_t(out.voxel_count()) * size_t(v.bits / 8));
  if (v.bits == 8) downsample_into<uint8_t>(v, out);
  else downsample_into<uint16_t>(v, out);
  return out;
}

Result<Volume> make_synthetic(const std::string& spec) {
  auto parsed = parse_synthetic(spec);
  if (!parsed.ok()) return parsed.status();
  auto [kind, dims] = *parsed;
  if (Status s = validate_dims(dims, 8); !s.ok()) return s;
  Volume v;
  v.name = kind + "_" + dims_text(dims);
  v.dims = dims;
  v.bytes.assign(size_t(v.voxel_count()), 0);
  const Vec3 c{float(dims[0] - 1) / 2, float(dims[1] - 1) / 2, float(dims[2] - 1) / 2};
  const float r = 0.4f * float(std::min({dims[0], dims[1], dims[2]}) - 1);
  if (kind == "blobs") {
    fill_blobs(v);
  } else if (kind == "sphere") {
    // A ball whose value falls off linearly from 255 at the centre to 0 at radius r.
    fill_by_position(v, [&](int x, int y, int z) {
      float d = length(Vec3{float(x), float(y), float(z)} - c) / r;
      return uint8_t(d >= 1 ? 0 : 255.f * (1 - d) + 0.5f);
    });
  } else if (kind == "cube") {
    // A homogeneous cube (value 200) covering the middle half of each axis.
    fill_by_position(v, [&](int x, int y, int z) {
      Vec3 p{float(x), float(y), float(z)};
      for (int a = 0; a < 3; ++a)
        if (std::abs(p[a] - c[a]) > 0.25f * float(dims[a] - 1)) return uint8_t(0);
      return uint8_t(200);
    });
  } else if (kind == "labels") {
    v.labels = true;
    const Vec3 ball{c.x - 0.125f * float(dims[0] - 1), c.y, c.z};
    const float ball_r = 0.1f * float(std::min({dims[0], dims[1], dims[2]}) - 1);
    fill_by_position(v, [&](int x, int y, int z) {
      Vec3 p{float(x), float(y), float(z)};
      for (int a = 0; a < 3; ++a)
        if (std::abs(p[a] - c[a]) > 0.25f * float(dims[a] - 1)) return uint8_t(0);
      if (length(p - ball) <= ball_r) return uint8_t(3);
      return uint8_t(p.x < c.x ? 1 : 2);
    });
  } else if (kind == "ramp") {
    fill_by_position(v, [&](int x, int, int) {
      return uint8_t(255 * x / std::max(dims[0] - 1, 1));
    });
  } else if (kind != "empty") {
    return Status::error("unknown synthetic volume kind '" + kind +
                         "' (blobs, sphere, cube, ramp, labels, empty)");
  }
  return v;
}

}  // namespace ra
