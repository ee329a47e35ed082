// The ray-casting kernel: one ray through one brick. Everything here is per sample or per ray, so it
// is all inline templates with no allocation and no virtual call; the partitions in renderer.cpp
// decide which rays meet which bricks.
//
// A ray is parametrised by world distance t from its origin. Sample k sits at t = k * step for every
// brick and every partition, and a brick takes exactly the samples whose t falls in its half-open
// interval [t0, t1) along the ray. The interval comes from the brick-grid planes with the same
// floating-point expression everywhere, so neighbouring bricks' intervals meet exactly and each
// sample is taken once, by one brick, whichever partition runs.
#pragma once

#include <algorithm>
#include <climits>
#include <cmath>
#include <limits>

#include "bricks.h"
#include "camera.h"
#include "transfer_function.h"

namespace ra {

enum class Mode { composite, mip };

// What a composite sample does: the bits of the kernels' template flag, so a frame pays only for
// the code it uses (without kShade and kGradientOpacity it takes no gradient). kLabels: the
// voxels are label ids, never interpolated (BrickSampler::label); with kShade a label
// is shaded by the gradient of the visible labels' opacity, so the boundaries of what shows are
// smooth surfaces. kCubic: values and gradients of the tricubic B-spline (Filter::tricubic), in
// composite and MIP kernels alike.
enum SampleUse : int { kShade = 1, kGradientOpacity = 2, kLabels = 4, kCubic = 8 };

// A ray in voxel coordinates (voxel (i,j,k) at (i,j,k)); t stays world distance.
struct Ray {
  Vec3 o, d, inv_d;  // origin, direction and 1/direction in voxel units per world unit
  Vec3 world_dir;    // unit world direction, for shading
  float t_min = 0;   // near plane (and the clip plane or box, when the ray enters the kept part)
  float t_max = 1e30f;  // the clip plane or box, where the ray leaves the kept part
};

inline Ray make_ray(Vec3 origin_world, Vec3 dir_world, Vec3 inv_spacing, float t_min) {
  Ray r;
  r.o = mul(origin_world, inv_spacing);
  r.d = mul(dir_world, inv_spacing);
  for (int a = 0; a < 3; ++a) r.inv_d[a] = r.d[a] != 0 ? 1.f / r.d[a] : 0.f;
  r.world_dir = dir_world;
  r.t_min = std::max(0.f, t_min);
  return r;
}

constexpr float kFar = 1e30f;

// The same ray in the voxel coordinates of multiresolution level l, whose voxels are 2^l times
// as far apart (coarse voxel i on fine voxel 2^l i): t, and so every sample's position, is kept.
inline Ray at_level(Ray r, int l) {
  if (l == 0) return r;
  const float s = std::ldexp(1.f, -l);
  r.o = r.o * s;
  r.d = r.d * s;
  r.inv_d = r.inv_d * (1 / s);
  return r;
}

// Keeps the part of a ray (origin o, unit direction d, world units) on the kept side of a clip
// plane: dot(normal, p) <= offset.
inline void clip(Ray& r, Vec3 o, Vec3 d, const ClipPlane& c) {
  float side = dot(c.normal, o) - c.offset, speed = dot(c.normal, d);
  if (speed > 0) r.t_max = std::min(r.t_max, -side / speed);   // enters the clipped side
  else if (speed < 0) r.t_min = std::max(r.t_min, -side / speed);  // leaves it
  else if (side > 0) r.t_min = kFar;                             // parallel, all clipped
}

// Keeps the part of a ray (origin o, unit direction d, world units) inside a clip box: the
// ray-box interval, exact for both kernels since they take the samples of [t_min, t_max).
inline void clip(Ray& r, Vec3 o, Vec3 d, const ClipBox& b) {
  for (int a = 0; a < 3; ++a) {
    if (d[a] == 0) {
      if (o[a] < b.min[a] || o[a] > b.max[a]) r.t_min = kFar;  // parallel, outside
      continue;
    }
    float t0 = (b.min[a] - o[a]) / d[a], t1 = (b.max[a] - o[a]) / d[a];
    if (t0 > t1) std::swap(t0, t1);
    r.t_min = std::max(r.t_min, t0);
    r.t_max = std::min(r.t_max, t1);
  }
}

// The ray's t-range inside the slab [lo, hi) of axis a (half-open in t as well).
inline void slab(const Ray& r, int a, float lo, float hi, float& t0, float& t1) {
  float d = r.d[a], o = r.o[a], inv = r.inv_d[a];
  if (d > 0) {
    t0 = (lo - o) * inv;
    t1 = (hi - o) * inv;
  } else if (d < 0) {
    t0 = (hi - o) * inv;
    t1 = (lo - o) * inv;
  } else if (o >= lo && o < hi) {
    t0 = -kFar;
    t1 = kFar;
  } else {
    t0 = kFar;
    t1 = -kFar;
  }
}

// Sample indices [k0, k1) a box of slabs takes, given per-axis slab rows (index into planes).
struct SampleRange { int k0 = 0, k1 = 0; };

// inv_step = 1 / step, the same float everywhere, so every brick rounds alike.
inline SampleRange sample_range(float t0, float t1, const Ray& r, float inv_step) {
  t0 = std::max(t0, r.t_min);
  t1 = std::min(t1, r.t_max);
  if (!(t0 < t1)) return {};
  // Clamp before converting: an axis-parallel ray's slabs are infinite.
  float k0 = std::ceil(std::clamp(t0 * inv_step, -1e9f, 1e9f));
  float k1 = std::ceil(std::clamp(t1 * inv_step, -1e9f, 1e9f));
  return {int(k0), int(k1)};
}

inline void brick_interval(const BrickedVolume& v, const Brick& b, const Ray& r, float& t0,
                           float& t1) {
  t0 = -kFar;
  t1 = kFar;
  for (int a = 0; a < 3; ++a) {
    const std::vector<float>& p = v.planes(a);
    float s0, s1;
    slab(r, a, p[b.index[a]], p[b.index[a] + 1], s0, s1);
    t0 = std::max(t0, s0);
    t1 = std::min(t1, s1);
  }
}

// Reads one brick's stored voxels.
template <class T>
struct BrickSampler {
  const T* base;
  int sx, sxy;       // strides
  Vec3 origin;       // voxel coordinates of stored element 0 (lo - 1)
  int max_i[3];      // largest valid lower corner per axis: stored - 2

  BrickSampler(const BrickedVolume& v, const Brick& b) : base(v.voxels<T>(b)) {
    sx = b.stored[0];
    sxy = b.stored[0] * b.stored[1];
    origin = {float(b.lo[0] - 1), float(b.lo[1] - 1), float(b.lo[2] - 1)};
    for (int a = 0; a < 3; ++a) max_i[a] = b.stored[a] - 2;
  }

  // Trilinear interpolation of f(voxel) at a position in local coordinates (relative to origin).
  template <class F>
  float trilinear(Vec3 p, F f) const {
    int ix = std::clamp(int(p.x), 0, max_i[0]);
    int iy = std::clamp(int(p.y), 0, max_i[1]);
    int iz = std::clamp(int(p.z), 0, max_i[2]);
    float wx = p.x - float(ix), wy = p.y - float(iy), wz = p.z - float(iz);
    const T* c = base + ix + sx * iy + sxy * iz;
    float c00 = f(c[0]) + wx * (f(c[1]) - f(c[0]));
    float c10 = f(c[sx]) + wx * (f(c[sx + 1]) - f(c[sx]));
    float c01 = f(c[sxy]) + wx * (f(c[sxy + 1]) - f(c[sxy]));
    float c11 = f(c[sxy + sx]) + wx * (f(c[sxy + sx + 1]) - f(c[sxy + sx]));
    float c0 = c00 + wy * (c10 - c00);
    float c1 = c01 + wy * (c11 - c01);
    return c0 + wz * (c1 - c0);
  }

  // Central-difference gradient of the trilinear field of f(voxel), per voxel.
  template <class F>
  Vec3 gradient(Vec3 p, F f) const {
    return {0.5f * (trilinear({p.x + 1, p.y, p.z}, f) - trilinear({p.x - 1, p.y, p.z}, f)),
            0.5f * (trilinear({p.x, p.y + 1, p.z}, f) - trilinear({p.x, p.y - 1, p.z}, f)),
            0.5f * (trilinear({p.x, p.y, p.z + 1}, f) - trilinear({p.x, p.y, p.z - 1}, f))};
  }

  static float value(T v) { return float(v); }
  float sample(Vec3 p) const { return trilinear(p, value); }  // the trilinear value
  Vec3 gradient(Vec3 p) const { return gradient(p, value); }   // in value per voxel

  // The tricubic B-spline at p, of the 4x4x4 voxels around its cell, and its gradient (per
  // voxel, the spline's own derivative). The stored border (one voxel below a brick's cells, two
  // above) holds them all. The weights of each axis sum to 1 and reproduce linear functions.
  float tricubic(Vec3 p) const {
    Cubic c = cubic(p);
    return weigh(c, c.w[0], c.w[1], c.w[2]);
  }
  Vec3 tricubic_gradient(Vec3 p) const {
    Cubic c = cubic(p);
    return {weigh(c, c.d[0], c.w[1], c.w[2]), weigh(c, c.w[0], c.d[1], c.w[2]),
            weigh(c, c.w[0], c.w[1], c.d[2])};
  }
  struct Cubic {
    const T* first;       // voxel (-1, -1, -1) of the cell's
    float w[3][4], d[3][4];  // per axis the four voxels' weights and their derivatives
  };
  Cubic cubic(Vec3 p) const {
    Cubic c;
    int i[3];
    for (int a = 0; a < 3; ++a) {
      i[a] = std::clamp(int(p[a]), 1, max_i[a] - 1);
      const float t = p[a] - float(i[a]), u = 1 - t, t2 = t * t, t3 = t2 * t;
      c.w[a][0] = u * u * u * (1.f / 6);
      c.w[a][1] = (3 * t3 - 6 * t2 + 4) * (1.f / 6);
      c.w[a][2] = (-3 * t3 + 3 * t2 + 3 * t + 1) * (1.f / 6);
      c.w[a][3] = t3 * (1.f / 6);
      c.d[a][0] = -0.5f * u * u;
      c.d[a][1] = 0.5f * (3 * t2 - 4 * t);
      c.d[a][2] = 0.5f * (-3 * t2 + 2 * t + 1);
      c.d[a][3] = 0.5f * t2;
    }
    c.first = base + (i[0] - 1) + sx * (i[1] - 1) + sxy * (i[2] - 1);
    return c;
  }
  float weigh(const Cubic& c, const float* wx, const float* wy, const float* wz) const {
    float sum = 0;
    for (int z = 0; z < 4; ++z) {
      float plane = 0;
      for (int y = 0; y < 4; ++y) {
        const T* row = c.first + sx * y + sxy * z;
        plane += wy[y] * (wx[0] * float(row[0]) + wx[1] * float(row[1]) + wx[2] * float(row[2]) +
                          wx[3] * float(row[3]));
      }
      sum += wz[z] * plane;
    }
    return sum;
  }

  // The label at p, never an interpolated id: of the eight corner ids of p's cell, the one whose
  // trilinear weights sum highest. Where the cell holds one id that is it; where two meet, the
  // boundary is the smooth surface where each weighs half, not the stairs of the nearest voxel.
  int label(Vec3 p) const {
    int ix = std::clamp(int(p.x), 0, max_i[0]);
    int iy = std::clamp(int(p.y), 0, max_i[1]);
    int iz = std::clamp(int(p.z), 0, max_i[2]);
    const T* c = base + ix + sx * iy + sxy * iz;
    const T id[8] = {c[0], c[1], c[sx], c[sx + 1], c[sxy], c[sxy + 1], c[sxy + sx], c[sxy + sx + 1]};
    bool one = true;
    for (int i = 1; i < 8; ++i) one &= id[i] == id[0];
    if (one) return id[0];
    const float wx = p.x - float(ix), wy = p.y - float(iy), wz = p.z - float(iz);
    const float ux = 1 - wx, uy = 1 - wy, uz = 1 - wz;
    const float w[8] = {ux * uy * uz, wx * uy * uz, ux * wy * uz, wx * wy * uz,
                        ux * uy * wz, wx * uy * wz, ux * wy * wz, wx * wy * wz};
    int best = 0;
    float best_weight = -1;
    for (int j = 0; j < 8; ++j) {
      float sum = 0;
      for (int i = 0; i < 8; ++i) sum += id[i] == id[j] ? w[i] : 0.f;
      if (sum > best_weight) best = j, best_weight = sum;
    }
    return id[best];
  }

  // Empty-space skipping for label maps (set by skip_empty()): one byte per macrocell, zero
  // where no voxel of the macrocell's corners shows, as the packet kernel reads it. A sample's
  // label is a corner of its cell, so a sample in an empty macrocell shows nothing.
  const uint8_t* occupancy = nullptr;
  int mx = 0, mxy = 0, max_m[3] = {};

  void skip_empty(const uint8_t* cells, const Dims& macrocells) {
    occupancy = cells;
    mx = macrocells[0];
    mxy = macrocells[0] * macrocells[1];
    for (int a = 0; a < 3; ++a) max_m[a] = macrocells[a] - 1;
  }
  // The macrocell of the cell at p on one axis: stored coordinates [8m + 1, 8m + 9).
  int macrocell(Vec3 p, int a) const {
    return std::min(std::max(std::clamp(int(p[a]), 0, max_i[a]) - 1, 0) / kMacrocell, max_m[a]);
  }
  // Steps of dp from p in an empty macrocell to the first sample past it (>= 1), or 0 if p's
  // macrocell shows something.
  int empty_steps(Vec3 p, Vec3 dp) const {
    const int m[3] = {macrocell(p, 0), macrocell(p, 1), macrocell(p, 2)};
    if (occupancy[m[0] + mx * m[1] + mxy * m[2]]) return 0;
    float steps = 1e9f;
    for (int a = 0; a < 3; ++a) {
      if (dp[a] == 0) continue;
      const float lower = float(m[a] * kMacrocell + 1);
      steps = std::min(steps, ((dp[a] > 0 ? lower + kMacrocell : lower) - p[a]) / dp[a]);
    }
    return std::max(1, int(std::ceil(steps)));
  }
};

// Constants of one frame that the kernel reads.
struct KernelParams {
  const Rgba* table = nullptr;
  const uint16_t* half_table = nullptr;  // the same in half precision, for the packet kernel
  // The half table's opacity is zero outside entries [shown_first, shown_last] (shown_entries):
  // the packet kernels look up no sample whose entry lies outside, as it adds nothing.
  int shown_first = 0, shown_last = INT_MAX;
  float scale = 1;       // value -> table index
  float step = 1;        // world distance between samples
  float inv_step = 1;
  float ert = 1;         // stop a ray at this opacity; >= 1 never stops
  Vec3 inv_spacing{1, 1, 1};
  // Gradient opacity (SampleTable::gradient_factor), read only by kernels built with it.
  const float* gradient_factor = nullptr;
  float gradient_scale = 0;
  // Label maps: the level's macrocell occupancy (Brick::macrocell_offset indexes it), for the
  // scalar kernel's empty-space skipping; none: every sample is taken.
  const uint8_t* occupancy = nullptr;
};

// A brick's sampler for kernel G, skipping empty macrocells where the kernel does.
template <class T, int G>
BrickSampler<T> sampler_for(const BrickedVolume& v, const Brick& b, const KernelParams& k) {
  BrickSampler<T> s(v, b);
  if constexpr ((G & kLabels) != 0)
    if (k.occupancy) s.skip_empty(k.occupancy + b.macrocell_offset, b.macrocells);
  return s;
}

// The gradient opacity factor at a world-unit gradient (value per unit length).
inline float gradient_factor(Vec3 g, const KernelParams& k) {
  const float i =
      std::min(std::sqrt(dot(g, g)) * k.gradient_scale + 0.5f, float(kGradientEntries - 1));
  return k.gradient_factor[int(i)];
}

// Phong with a headlight: two-sided diffuse and specular, light along the view ray; g is the
// gradient in world units.
inline Rgba shade(Rgba c, Vec3 g, Vec3 ray_dir) {
  constexpr float ka = 0.3f, kd = 0.7f, ks = 0.3f;
  float len2 = dot(g, g);
  if (len2 < 1e-6f) return {c.r * (ka + kd), c.g * (ka + kd), c.b * (ka + kd), c.a};
  float cosine = std::abs(dot(g, ray_dir)) / std::sqrt(len2);
  float diffuse = ka + kd * cosine;
  float s2 = cosine * cosine, s4 = s2 * s2, s8 = s4 * s4, s16 = s8 * s8;  // shininess 24
  float specular = ks * s16 * s8 * c.a;
  return {std::min(c.r * diffuse + specular, c.a), std::min(c.g * diffuse + specular, c.a),
          std::min(c.b * diffuse + specular, c.a), c.a};
}

// Front-to-back compositing of samples [k0, k1) of a ray through one brick onto acc.
// G: SampleUse bits. Returns the samples taken.
template <class T, int G>
inline int march_composite(const BrickSampler<T>& s, const Ray& r, SampleRange range,
                           const KernelParams& k, Rgba& acc) {
  Vec3 p = r.o + r.d * (float(range.k0) * k.step) - s.origin;
  const Vec3 dp = r.d * k.step;
  // A label's opacity (the table's, step-corrected: zero exactly where the label is hidden).
  const auto label_opacity = [&k](T id) { return k.table[id].a; };
  int taken = 0;
  for (int i = range.k0; i < range.k1; ++i, p = p + dp) {
    Rgba c;
    if constexpr ((G & kLabels) != 0) {
      if (s.occupancy)
        if (const int n = s.empty_steps(p, dp); n > 1) {  // jump to the sample past the cell
          i += n - 1;
          p = p + dp * float(n - 1);
          continue;
        }
      ++taken;
      c = k.table[s.label(p)];
    } else {
      ++taken;
      const float v = (G & kCubic) != 0 ? s.tricubic(p) : s.sample(p);
      c = k.table[int(v * k.scale + 0.5f)];  // the spline's weights are positive: v is in range
    }
    if (c.a <= 0) continue;
    if constexpr ((G & (kShade | kGradientOpacity)) != 0) {
      // Value (or, for labels, opacity) per unit of world length.
      const Vec3 g = mul((G & kLabels) != 0   ? s.gradient(p, label_opacity)
                         : (G & kCubic) != 0 ? s.tricubic_gradient(p)
                                             : s.gradient(p),
                         k.inv_spacing);
      if constexpr ((G & kGradientOpacity) != 0) {
        const float f = gradient_factor(g, k);
        c = {c.r * f, c.g * f, c.b * f, c.a * f};
      }
      if constexpr ((G & kShade) != 0) c = shade(c, g, r.world_dir);
    }
    float t = 1 - acc.a;
    acc.r += t * c.r;
    acc.g += t * c.g;
    acc.b += t * c.b;
    acc.a += t * c.a;
    if (acc.a >= k.ert) break;
  }
  return taken;
}

// Maximum intensity along samples [k0, k1); acc.r holds the maximum value, acc.a = 1 once hit.
// G: kCubic or not.
template <class T, int G>
inline int march_mip(const BrickSampler<T>& s, const Ray& r, SampleRange range,
                     const KernelParams& k, Rgba& acc) {
  Vec3 p = r.o + r.d * (float(range.k0) * k.step) - s.origin;
  const Vec3 dp = r.d * k.step;
  float m = acc.a > 0 ? acc.r : -1.f;
  for (int i = range.k0; i < range.k1; ++i, p = p + dp)
    m = std::max(m, (G & kCubic) != 0 ? s.tricubic(p) : s.sample(p));
  if (range.k1 > range.k0) acc = {m, 0, 0, 1};
  return std::max(0, range.k1 - range.k0);
}

}  // namespace ra
