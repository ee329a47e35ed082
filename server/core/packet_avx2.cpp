// The AVX2 packet kernel, for CPUs without AVX-512 (AMD before Zen 4, most Intel client parts):
// a packet's 16 rays march as two halves of 8 lanes, each exactly as the AVX-512 kernel marches
// its 16 (packet_avx512.cpp explains the steps), so both take the same samples at the same t.
// AVX2 has no mask registers: a lane set is an int of 8 bits for the control flow and a vector
// of all-ones lanes for blends and gathers. Built with AVX2, FMA and F16C code generation for
// this file only.
#include <immintrin.h>

#include <algorithm>
#include <bit>
#include <climits>

#include "packet.h"

namespace ra {
namespace {

using V = __m256;
using I = __m256i;

int bits_of(V m) { return _mm256_movemask_ps(m); }
int bits_of(I m) { return _mm256_movemask_ps(_mm256_castsi256_ps(m)); }
// The lanes of `m`'s bits as a vector mask.
I lanes_of(int m) {
  const I bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  return _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(m), bit), bit);
}
V lanes_ps(int m) { return _mm256_castsi256_ps(lanes_of(m)); }
// Four lanes' bits as a mask of 64-bit lanes.
I quads_of(int m) {
  const I bit = _mm256_setr_epi64x(1, 2, 4, 8);
  return _mm256_cmpeq_epi64(_mm256_and_si256(_mm256_set1_epi64x(m), bit), bit);
}
V blend(V a, V b, int m) { return _mm256_blendv_ps(a, b, lanes_ps(m)); }  // b where m
V abs_ps(V v) { return _mm256_and_ps(v, _mm256_castsi256_ps(_mm256_set1_epi32(0x7FFFFFFF))); }
int lt(V a, V b) { return bits_of(_mm256_cmp_ps(a, b, _CMP_LT_OQ)); }
V lerp(V w, V a, V b) { return _mm256_fmadd_ps(w, _mm256_sub_ps(b, a), a); }

// Lanes h .. h + 7 of the packet. `first`: the first sample of any of its 16 lanes, which
// positions and chunks count from (as in the AVX-512 kernel: the same roundings).
template <int Bits, bool Skip, int G>
PacketCount march(const PacketBrick& br, const KernelParams& k, Packet& p, int h, int first) {
  const I k0 = _mm256_load_si256(reinterpret_cast<const I*>(p.k0 + h));
  const I k1 = _mm256_load_si256(reinterpret_cast<const I*>(p.k1 + h));
  const int live = bits_of(_mm256_cmpgt_epi32(k1, k0));
  if (!live) return {};
  int last = INT_MIN;
  for (int l = 0; l < 8; ++l)
    if (live >> l & 1) last = std::max(last, p.k1[h + l]);

  const V step = _mm256_set1_ps(k.step);
  const V dx = _mm256_mul_ps(_mm256_load_ps(p.dx + h), step);
  const V dy = _mm256_mul_ps(_mm256_load_ps(p.dy + h), step);
  const V dz = _mm256_mul_ps(_mm256_load_ps(p.dz + h), step);
  const V t0 = _mm256_set1_ps(float(first) * k.step);
  const V px = _mm256_fmadd_ps(_mm256_load_ps(p.dx + h), t0, _mm256_load_ps(p.ox + h));
  const V py = _mm256_fmadd_ps(_mm256_load_ps(p.dy + h), t0, _mm256_load_ps(p.oy + h));
  const V pz = _mm256_fmadd_ps(_mm256_load_ps(p.dz + h), t0, _mm256_load_ps(p.oz + h));

  V ar = _mm256_load_ps(p.r + h), ag = _mm256_load_ps(p.g + h), ab = _mm256_load_ps(p.b + h),
    aa = _mm256_load_ps(p.a + h);
  const V one = _mm256_set1_ps(1), ert = _mm256_set1_ps(k.ert);
  const V scale = _mm256_set1_ps(k.scale), half = _mm256_set1_ps(0.5f), zf = _mm256_setzero_ps();
  const I zero = _mm256_setzero_si256();
  const I mx = _mm256_set1_epi32(br.max_i[0]), my = _mm256_set1_epi32(br.max_i[1]),
          mz = _mm256_set1_epi32(br.max_i[2]);
  const I sx = _mm256_set1_epi32(br.sx), sxy = _mm256_set1_epi32(br.sxy);
  const I byte = _mm256_set1_epi32(0xFF), low16 = _mm256_set1_epi32(0xFFFF);
  const int* base = reinterpret_cast<const int*>(br.base);
  auto byte_of = [&](I v, int x) {
    if (x == 0) return _mm256_and_si256(v, byte);
    if (x == 3) return _mm256_srli_epi32(v, 24);
    const I pick = _mm256_or_si256(_mm256_setr_epi32(0, 4, 8, 12, 0, 4, 8, 12),
                                   _mm256_set1_epi32(int(0x80808000u) | x));
    return _mm256_shuffle_epi8(v, pick);
  };
  const V eighth = _mm256_set1_ps(1.f / kMacrocell);
  const V minus_eighth = _mm256_set1_ps(-1.f / kMacrocell);
  auto last_cell = [&](int a) {
    return _mm256_set1_ps(
        float(std::min(br.max_m[a], std::max(br.max_i[a] - 1, 0) / kMacrocell)));
  };
  const V last_mx = last_cell(0), last_my = last_cell(1), last_mz = last_cell(2);
  const V cells_x = _mm256_set1_ps(float(br.mx)), cells_xy = _mm256_set1_ps(float(br.mxy));
  auto cell_axis = [&](V q, V last_m) {
    V m = _mm256_fmadd_ps(q, eighth, minus_eighth);
    m = _mm256_min_ps(_mm256_max_ps(m, zf), last_m);
    return _mm256_floor_ps(m);
  };
  auto cell_at = [&](V f) {
    return _mm256_fmadd_ps(
        cell_axis(_mm256_fmadd_ps(dz, f, pz), last_mz), cells_xy,
        _mm256_fmadd_ps(cell_axis(_mm256_fmadd_ps(dy, f, py), last_my), cells_x,
                        cell_axis(_mm256_fmadd_ps(dx, f, px), last_mx)));
  };
  struct Crossing {
    V at, every;
  };
  auto crossing = [&](V f, V d, V inv, V o, V last_m) {
    const V q = _mm256_fmadd_ps(d, f, o), edge = _mm256_set1_ps(float(kMacrocell));
    const V forward = _mm256_cmp_ps(d, zf, _CMP_GT_OQ);
    const V moving = _mm256_or_ps(forward, _mm256_cmp_ps(d, zf, _CMP_LT_OQ));
    const V lower = _mm256_fmadd_ps(cell_axis(q, last_m), edge, one);
    const V to = _mm256_blendv_ps(lower, _mm256_add_ps(lower, edge), forward);
    return Crossing{_mm256_blendv_ps(_mm256_set1_ps(1e9f),
                                     _mm256_fmadd_ps(_mm256_sub_ps(to, q), inv, f), moving),
                    _mm256_and_ps(moving, _mm256_mul_ps(edge, abs_ps(inv)))};
  };
  // Trilinear value at local positions (q), for the lanes in `mask`.
  auto sample_at = [&](V qx, V qy, V qz, I mask) {
    const I ix = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qx), zero), mx);
    const I iy = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qy), zero), my);
    const I iz = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qz), zero), mz);
    const V wx = _mm256_sub_ps(qx, _mm256_cvtepi32_ps(ix));
    const V wy = _mm256_sub_ps(qy, _mm256_cvtepi32_ps(iy));
    const V wz = _mm256_sub_ps(qz, _mm256_cvtepi32_ps(iz));
    const I idx = _mm256_add_epi32(
        ix, _mm256_add_epi32(_mm256_mullo_epi32(iy, sx), _mm256_mullo_epi32(iz, sxy)));
    constexpr int kScale = Bits / 8;
    const I i01 = _mm256_add_epi32(idx, sx), i10 = _mm256_add_epi32(idx, sxy),
            i11 = _mm256_add_epi32(i10, sx);
    const I g00 = _mm256_mask_i32gather_epi32(zero, base, idx, mask, kScale);
    const I g01 = _mm256_mask_i32gather_epi32(zero, base, i01, mask, kScale);
    const I g10 = _mm256_mask_i32gather_epi32(zero, base, i10, mask, kScale);
    const I g11 = _mm256_mask_i32gather_epi32(zero, base, i11, mask, kScale);
    auto lerp_x = [&](I g) {
      V a, b;
      if constexpr (Bits == 8) {
        a = _mm256_cvtepi32_ps(byte_of(g, 0));
        b = _mm256_cvtepi32_ps(byte_of(g, 1));
      } else {
        a = _mm256_cvtepi32_ps(_mm256_and_si256(g, low16));
        b = _mm256_cvtepi32_ps(_mm256_srli_epi32(g, 16));
      }
      return lerp(wx, a, b);
    };
    const V c0 = lerp(wy, lerp_x(g00), lerp_x(g01)), c1 = lerp(wy, lerp_x(g10), lerp_x(g11));
    return lerp(wz, c0, c1);
  };
  auto gradient = [&](V qx, V qy, V qz, I mask, V& gx, V& gy, V& gz) {
    auto diff = [&](V ox, V oy, V oz) {
      return _mm256_mul_ps(half, _mm256_sub_ps(sample_at(_mm256_add_ps(qx, ox), _mm256_add_ps(qy, oy),
                                                          _mm256_add_ps(qz, oz), mask),
                                                sample_at(_mm256_sub_ps(qx, ox), _mm256_sub_ps(qy, oy),
                                                          _mm256_sub_ps(qz, oz), mask)));
    };
    gx = _mm256_mul_ps(diff(one, zf, zf), _mm256_set1_ps(k.inv_spacing.x));
    gy = _mm256_mul_ps(diff(zf, one, zf), _mm256_set1_ps(k.inv_spacing.y));
    gz = _mm256_mul_ps(diff(zf, zf, one), _mm256_set1_ps(k.inv_spacing.z));
  };
  // 8-bit voxels with a gradient: 12 rows of four voxels give the sample and its six neighbours.
  constexpr bool kRows = Bits == 8 && G != 0;
  struct Rows {
    I idx;
    V wx, wy, wz;
    int lanes;
    V f[4][4];
  };
  auto row_at = [&](const Rows& r, int oy, int oz, I mask) {
    const I at = _mm256_add_epi32(r.idx, _mm256_set1_epi32(oy * br.sx + oz * br.sxy - 1));
    return _mm256_mask_i32gather_epi32(zero, base, at, mask, 1);
  };
  auto voxel = [&](I row, int x) { return _mm256_cvtepi32_ps(byte_of(row, x)); };
  auto bilinear = [&](const Rows& r, V a, V b, V c, V d) {
    return lerp(r.wz, lerp(r.wy, a, b), lerp(r.wy, c, d));
  };
  auto rows_at = [&](V qx, V qy, V qz, int mask) {
    Rows r;
    const I ix = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qx), zero), mx);
    const I iy = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qy), zero), my);
    const I iz = _mm256_min_epi32(_mm256_max_epi32(_mm256_cvttps_epi32(qz), zero), mz);
    r.wx = _mm256_sub_ps(qx, _mm256_cvtepi32_ps(ix));
    r.wy = _mm256_sub_ps(qy, _mm256_cvtepi32_ps(iy));
    r.wz = _mm256_sub_ps(qz, _mm256_cvtepi32_ps(iz));
    r.idx = _mm256_add_epi32(
        ix, _mm256_add_epi32(_mm256_mullo_epi32(iy, sx), _mm256_mullo_epi32(iz, sxy)));
    auto inside = [&](I i, I m) {  // 0 < i < m
      return _mm256_and_si256(_mm256_cmpgt_epi32(i, zero), _mm256_cmpgt_epi32(m, i));
    };
    r.lanes = mask & bits_of(_mm256_and_si256(inside(ix, mx),
                                              _mm256_and_si256(inside(iy, my), inside(iz, mz))));
    const I in = lanes_of(r.lanes);
    for (int n = 0; n < 4; ++n) {
      const I row = row_at(r, n & 1, n >> 1, in);
      for (int x = 0; x < 4; ++x) r.f[n][x] = voxel(row, x);
    }
    return r;
  };
  auto rows_value = [&](const Rows& r) {
    return bilinear(r, lerp(r.wx, r.f[0][1], r.f[0][2]), lerp(r.wx, r.f[1][1], r.f[1][2]),
                    lerp(r.wx, r.f[2][1], r.f[2][2]), lerp(r.wx, r.f[3][1], r.f[3][2]));
  };
  auto rows_gradient = [&](const Rows& r, int mask, V& gx, V& gy, V& gz) {
    const I in = lanes_of(mask);
    auto at = [&](int o, int n) { return lerp(r.wx, r.f[n][o], r.f[n][o + 1]); };
    auto far_row = [&](int oy, int oz) {
      const I row = row_at(r, oy, oz, in);
      return lerp(r.wx, voxel(row, 1), voxel(row, 2));
    };
    const V c[4] = {at(1, 0), at(1, 1), at(1, 2), at(1, 3)};
    const V x1 = bilinear(r, at(2, 0), at(2, 1), at(2, 2), at(2, 3));
    const V x0 = bilinear(r, at(0, 0), at(0, 1), at(0, 2), at(0, 3));
    const V y1 = bilinear(r, c[1], far_row(2, 0), c[3], far_row(2, 1));
    const V y0 = bilinear(r, far_row(-1, 0), c[0], far_row(-1, 1), c[2]);
    const V z1 = bilinear(r, c[2], c[3], far_row(0, 2), far_row(1, 2));
    const V z0 = bilinear(r, far_row(0, -1), far_row(1, -1), c[0], c[1]);
    gx = _mm256_mul_ps(_mm256_mul_ps(half, _mm256_sub_ps(x1, x0)), _mm256_set1_ps(k.inv_spacing.x));
    gy = _mm256_mul_ps(_mm256_mul_ps(half, _mm256_sub_ps(y1, y0)), _mm256_set1_ps(k.inv_spacing.y));
    gz = _mm256_mul_ps(_mm256_mul_ps(half, _mm256_sub_ps(z1, z0)), _mm256_set1_ps(k.inv_spacing.z));
  };
  const V gscale = _mm256_set1_ps(k.gradient_scale);
  const V glast = _mm256_set1_ps(float(kGradientEntries - 1));
  auto fade = [&](V gx, V gy, V gz, int mask, V& r, V& g, V& b, V& a) {
    const V len = _mm256_sqrt_ps(
        _mm256_fmadd_ps(gx, gx, _mm256_fmadd_ps(gy, gy, _mm256_mul_ps(gz, gz))));
    const V at = _mm256_min_ps(_mm256_fmadd_ps(len, gscale, half), glast);
    const V f = _mm256_mask_i32gather_ps(zf, k.gradient_factor, _mm256_cvttps_epi32(at),
                                         lanes_ps(mask), 4);
    r = _mm256_mul_ps(r, f), g = _mm256_mul_ps(g, f);
    b = _mm256_mul_ps(b, f), a = _mm256_mul_ps(a, f);
  };
  const V wdx = _mm256_load_ps(p.wx + h), wdy = _mm256_load_ps(p.wy + h),
          wdz = _mm256_load_ps(p.wz + h);
  auto shade = [&](V gx, V gy, V gz, V& r, V& g, V& b, V a) {
    const V len2 = _mm256_fmadd_ps(gx, gx, _mm256_fmadd_ps(gy, gy, _mm256_mul_ps(gz, gz)));
    const V flat = _mm256_cmp_ps(len2, _mm256_set1_ps(1e-6f), _CMP_LT_OQ);
    const V along = _mm256_fmadd_ps(gx, wdx, _mm256_fmadd_ps(gy, wdy, _mm256_mul_ps(gz, wdz)));
    const V cosine = _mm256_div_ps(abs_ps(along), _mm256_sqrt_ps(len2));
    constexpr float ka = 0.3f, kd = 0.7f, ks = 0.3f;
    V diffuse = _mm256_fmadd_ps(_mm256_set1_ps(kd), cosine, _mm256_set1_ps(ka));
    const V c2 = _mm256_mul_ps(cosine, cosine), c4 = _mm256_mul_ps(c2, c2),
            c8 = _mm256_mul_ps(c4, c4), c16 = _mm256_mul_ps(c8, c8);  // shininess 24
    V spec = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(ks), _mm256_mul_ps(c16, c8)), a);
    diffuse = _mm256_blendv_ps(diffuse, _mm256_set1_ps(ka + kd), flat);
    spec = _mm256_andnot_ps(flat, spec);
    r = _mm256_min_ps(_mm256_fmadd_ps(r, diffuse, spec), a);
    g = _mm256_min_ps(_mm256_fmadd_ps(g, diffuse, spec), a);
    b = _mm256_min_ps(_mm256_fmadd_ps(b, diffuse, spec), a);
  };
  int open = live & lt(aa, ert);
  I end = _mm256_blendv_epi8(k0, k1, lanes_of(open));
  int64_t taken = 0;
  // The samples in chunks of 64, each lane's as bits of a 64-bit mask: lanes 0-3 in `low`,
  // 4-7 in `high`.
  constexpr int kChunk = 64;
  const I first_i = _mm256_set1_epi32(first);
  const I one64 = _mm256_set1_epi64x(1);
  auto mark = [&](I& bits, int lanes, __m128i at, __m128i count) {
    const I ones = _mm256_sub_epi64(_mm256_sllv_epi64(one64, _mm256_cvtepu32_epi64(count)), one64);
    bits = _mm256_or_si256(bits, _mm256_and_si256(quads_of(lanes),
                                                  _mm256_sllv_epi64(ones, _mm256_cvtepu32_epi64(at))));
  };
  V next = _mm256_cvtepi32_ps(_mm256_sub_epi32(k0, first_i));
  Crossing cx{}, cy{}, cz{};
  if constexpr (Skip) {
    cx = crossing(next, dx, _mm256_div_ps(one, dx), px, last_mx);
    cy = crossing(next, dy, _mm256_div_ps(one, dy), py, last_my);
    cz = crossing(next, dz, _mm256_div_ps(one, dz), pz, last_mz);
  }
  const V k1_f = _mm256_cvtepi32_ps(_mm256_sub_epi32(k1, first_i));
  const int* table = reinterpret_cast<const int*>(k.half_table);
  const I shown_first = _mm256_set1_epi32(k.shown_first);
  const I shown_end = _mm256_set1_epi32(k.shown_last == INT_MAX ? INT_MAX : k.shown_last + 1);
  for (int c = first; c < last && open; c += kChunk) {
    const V ends = _mm256_min_ps(k1_f, _mm256_set1_ps(float(c + kChunk - first)));
    const I chunk = _mm256_set1_epi32(c - first);
    I low = zero, high = zero;
    for (int todo = open & lt(next, ends); todo; todo &= lt(next, ends)) {
      V stop = ends;
      int takes = todo;
      if constexpr (Skip) {
        const V cross = _mm256_ceil_ps(_mm256_min_ps(cx.at, _mm256_min_ps(cy.at, cz.at)));
        stop = _mm256_min_ps(_mm256_max_ps(cross, _mm256_add_ps(next, one)), ends);
        const V cell = cell_at(next);
        const I occupied = _mm256_mask_i32gather_epi32(
            zero, reinterpret_cast<const int*>(br.occupancy), _mm256_cvttps_epi32(cell),
            lanes_of(todo), 1);
        takes = todo & (~bits_of(_mm256_cmpeq_epi32(_mm256_and_si256(occupied, byte), zero)) |
                        bits_of(_mm256_cmp_ps(cell, cell_at(_mm256_sub_ps(stop, one)), _CMP_NEQ_UQ)));
        auto pass = [&](Crossing& a) {
          const V passed = _mm256_and_ps(lanes_ps(todo), _mm256_cmp_ps(a.at, stop, _CMP_LE_OQ));
          a.at = _mm256_blendv_ps(a.at, _mm256_add_ps(a.at, a.every), passed);
        };
        pass(cx), pass(cy), pass(cz);
      }
      const I from = _mm256_cvttps_epi32(next);
      const I at = _mm256_sub_epi32(from, chunk);
      const I run = _mm256_sub_epi32(_mm256_cvttps_epi32(stop), from);
      mark(low, takes & 15, _mm256_castsi256_si128(at), _mm256_castsi256_si128(run));
      mark(high, takes >> 4, _mm256_extracti128_si256(at, 1), _mm256_extracti128_si256(run, 1));
      next = blend(next, stop, todo);
    }
    const I both = _mm256_or_si256(low, high);
    const __m128i folded = _mm_or_si128(_mm256_castsi256_si128(both), _mm256_extracti128_si256(both, 1));
    uint64_t any = uint64_t(_mm_cvtsi128_si64(folded)) | uint64_t(_mm_extract_epi64(folded, 1));
    // The samples some lane takes, in order. Without rows each one's value is fetched a sample
    // ahead, so that its gathers overlap the lookups and compositing of the one before.
    struct Fetched {
      int j = 0, load = 0;  // the sample, counted from c, and the lanes that load it
      V qx, qy, qz, value;
    };
    auto fetch = [&](uint64_t samples) {
      Fetched f;
      if (!samples) return f;
      f.j = std::countr_zero(samples);
      const I bit = _mm256_set1_epi64x(int64_t(1) << f.j);
      auto has = [&](I b) {
        return _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(b, bit), bit)));
      };
      f.load = has(low) | has(high) << 4;
      if (!(f.load & open)) return f;  // (open only shrinks)
      const V fj = _mm256_set1_ps(float(c + f.j - first));
      f.qx = _mm256_fmadd_ps(dx, fj, px), f.qy = _mm256_fmadd_ps(dy, fj, py),
      f.qz = _mm256_fmadd_ps(dz, fj, pz);
      if constexpr (!kRows) f.value = sample_at(f.qx, f.qy, f.qz, lanes_of(f.load));
      return f;
    };
    Fetched ahead = fetch(any);
    for (; any; any &= any - 1) {
      const Fetched now = ahead;
      ahead = fetch(any & (any - 1));
      const int i = c + now.j, load = now.load;
      const int active = load & open;
      if (!active) continue;
      taken += std::popcount(unsigned(active));
      const V qx = now.qx, qy = now.qy, qz = now.qz;
      V value = now.value;
      [[maybe_unused]] Rows rows;
      if constexpr (kRows) {
        rows = rows_at(qx, qy, qz, load);
        value = rows_value(rows);
        if (const int off = load & ~rows.lanes)
          value = blend(value, sample_at(qx, qy, qz, lanes_of(off)), off);
      }
      const I entry = _mm256_cvttps_epi32(_mm256_fmadd_ps(value, scale, half));
      // Only the lanes whose entries the table shows anything for look them up: a step in which
      // no open lane does adds nothing. Entries of four halves (r, g, b, a), 8 bytes: one
      // 32-bit gather fetches (r, g), one (b, a); packing sorts out the channels, 8 halves each.
      // (The masks leave out `open`, which the compositing before sets, so that the gathers
      // need not wait for it.)
      const I looked = _mm256_andnot_si256(_mm256_cmpgt_epi32(shown_first, entry),
                                           _mm256_and_si256(lanes_of(load),
                                                            _mm256_cmpgt_epi32(shown_end, entry)));
      if (!(bits_of(looked) & open)) continue;
      const I rg = _mm256_mask_i32gather_epi32(zero, table, entry, looked, 8);
      const I ba = _mm256_mask_i32gather_epi32(zero, table + 1, entry, looked, 8);
      auto halves = [](I a, I b) {  // a's 8 halves, then b's
        return _mm256_permute4x64_epi64(_mm256_packus_epi32(a, b), 0xD8);
      };
      const I ga = halves(_mm256_srli_epi32(rg, 16), _mm256_srli_epi32(ba, 16));
      V sa = _mm256_cvtph_ps(_mm256_extracti128_si256(ga, 1));
      const int shows = load & bits_of(_mm256_cmp_ps(sa, zf, _CMP_GT_OQ));
      const int hit = shows & open;
      if constexpr (G != 0)
        if (!hit) continue;
      const I rb = halves(_mm256_and_si256(rg, low16), _mm256_and_si256(ba, low16));
      V sr = _mm256_cvtph_ps(_mm256_castsi256_si128(rb));
      V sg = _mm256_cvtph_ps(_mm256_castsi256_si128(ga));
      V sb = _mm256_cvtph_ps(_mm256_extracti128_si256(rb, 1));
      if constexpr (G != 0) {
        V gx, gy, gz;
        if constexpr (kRows) {
          rows_gradient(rows, shows & rows.lanes, gx, gy, gz);
          if (const int off = shows & ~rows.lanes) {
            V ox, oy, oz;
            gradient(qx, qy, qz, lanes_of(off), ox, oy, oz);
            gx = blend(gx, ox, off), gy = blend(gy, oy, off), gz = blend(gz, oz, off);
          }
        } else {
          gradient(qx, qy, qz, lanes_of(shows), gx, gy, gz);
        }
        if constexpr ((G & kGradientOpacity) != 0) fade(gx, gy, gz, shows, sr, sg, sb, sa);
        if constexpr ((G & kShade) != 0) shade(gx, gy, gz, sr, sg, sb, sa);
      }
      const V t = _mm256_sub_ps(one, aa);
      ar = blend(ar, _mm256_fmadd_ps(t, sr, ar), hit);
      ag = blend(ag, _mm256_fmadd_ps(t, sg, ag), hit);
      ab = blend(ab, _mm256_fmadd_ps(t, sb, ab), hit);
      aa = blend(aa, _mm256_fmadd_ps(t, sa, aa), hit);
      const int still = open & lt(aa, ert);
      end = _mm256_blendv_epi8(end, _mm256_set1_epi32(i + 1), lanes_of(open & ~still));
      open = still;
      if (!open) break;
    }
  }
  alignas(32) int32_t ends[8];
  _mm256_store_si256(reinterpret_cast<I*>(ends), end);
  int64_t accounted = 0;
  for (int l = 0; l < 8; ++l)
    if (live >> l & 1) accounted += ends[l] - p.k0[h + l];
  _mm256_store_ps(p.r + h, ar);
  _mm256_store_ps(p.g + h, ag);
  _mm256_store_ps(p.b + h, ab);
  _mm256_store_ps(p.a + h, aa);
  return {taken, accounted - taken};
}

template <int G>
PacketCount march_half(const PacketBrick& b, const KernelParams& k, Packet& p, int h, int first) {
  if (b.dense)
    return b.bits == 8 ? march<8, false, G>(b, k, p, h, first) : march<16, false, G>(b, k, p, h, first);
  return b.bits == 8 ? march<8, true, G>(b, k, p, h, first) : march<16, true, G>(b, k, p, h, first);
}

template <int G>
PacketCount march_both(const PacketBrick& brick, const KernelParams& k, Packet& p) {
  int first = INT_MAX;
  for (int l = 0; l < kPacketWidth; ++l)
    if (p.k0[l] < p.k1[l]) first = std::min(first, p.k0[l]);
  if (first == INT_MAX) return {};
  const PacketCount a = march_half<G>(brick, k, p, 0, first), b = march_half<G>(brick, k, p, 8, first);
  return {a.taken + b.taken, a.skipped + b.skipped};
}

}  // namespace

bool packets_avx2() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("f16c");
}

void half_table(const SampleTable& table, std::vector<uint16_t>& out) {
  const size_t n = table.entries.size() * 4;
  out.assign(n + 16, 0);
  const float* src = &table.entries[0].r;
  size_t i = 0;
  for (; i + 8 <= n; i += 8)
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out.data() + i),
                     _mm256_cvtps_ph(_mm256_loadu_ps(src + i), _MM_FROUND_TO_NEAREST_INT));
  for (; i < n; ++i)
    out[i] = uint16_t(_mm_extract_epi16(_mm_cvtps_ph(_mm_set_ss(src[i]), _MM_FROUND_TO_NEAREST_INT), 0));
}

PacketCount march_packet_avx2(const PacketBrick& brick, const KernelParams& k, Packet& p, int use) {
  switch (use) {
    case 0: return march_both<0>(brick, k, p);
    case kShade: return march_both<kShade>(brick, k, p);
    case kGradientOpacity: return march_both<kGradientOpacity>(brick, k, p);
    default: return march_both<kShade | kGradientOpacity>(brick, k, p);
  }
}

}  // namespace ra
