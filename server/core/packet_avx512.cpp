// The AVX-512 packet kernel. Built with AVX-512 code generation for this file only and chosen at
// run time, so one binary runs everywhere and uses AVX-512 where the CPU has it.
#include <immintrin.h>

#include <algorithm>

#include "packet.h"

namespace ra {

bool packets_supported() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512dq");
}

namespace {

// Steps (of d per step, 1/d = inv) from p to the exit of macrocell m along one axis, in stored
// coordinates where macrocell m spans [m * kMacrocell + 1, (m + 1) * kMacrocell + 1).
inline __m512 exit_steps(__m512 p, __m512i m, __m512 d, __m512 inv) {
  __m512 lower = _mm512_add_ps(_mm512_cvtepi32_ps(_mm512_slli_epi32(m, 3)), _mm512_set1_ps(1));
  __m512 upper = _mm512_add_ps(lower, _mm512_set1_ps(float(kMacrocell)));
  __mmask16 forward = _mm512_cmp_ps_mask(d, _mm512_setzero_ps(), _CMP_GT_OQ);
  __mmask16 backward = _mm512_cmp_ps_mask(d, _mm512_setzero_ps(), _CMP_LT_OQ);
  __m512 to = _mm512_mask_blend_ps(forward, lower, upper);
  __m512 steps = _mm512_mul_ps(_mm512_sub_ps(to, p), inv);
  return _mm512_mask_blend_ps(forward | backward, _mm512_set1_ps(1e9f), steps);
}

// Skip: look up each sample's macrocell first (the brick has empty ones). Without it every
// sample is taken, which is cheaper for bricks with no empty macrocell. G: SampleUse bits.
template <int Bits, bool Skip, int G>
PacketCount march(const PacketBrick& br, const KernelParams& k, Packet& p) {
  const __m512i k0 = _mm512_load_si512(p.k0), k1 = _mm512_load_si512(p.k1);
  __mmask16 live = _mm512_cmplt_epi32_mask(k0, k1);
  if (!live) return {};
  const int first = _mm512_mask_reduce_min_epi32(live, k0);
  const int last = _mm512_mask_reduce_max_epi32(live, k1);

  const __m512 step = _mm512_set1_ps(k.step);
  const __m512 dx = _mm512_mul_ps(_mm512_load_ps(p.dx), step);
  const __m512 dy = _mm512_mul_ps(_mm512_load_ps(p.dy), step);
  const __m512 dz = _mm512_mul_ps(_mm512_load_ps(p.dz), step);
  const __m512 inv_dx = _mm512_div_ps(_mm512_set1_ps(1), dx);
  const __m512 inv_dy = _mm512_div_ps(_mm512_set1_ps(1), dy);
  const __m512 inv_dz = _mm512_div_ps(_mm512_set1_ps(1), dz);
  const __m512 t0 = _mm512_set1_ps(float(first) * k.step);
  __m512 px = _mm512_fmadd_ps(_mm512_load_ps(p.dx), t0, _mm512_load_ps(p.ox));
  __m512 py = _mm512_fmadd_ps(_mm512_load_ps(p.dy), t0, _mm512_load_ps(p.oy));
  __m512 pz = _mm512_fmadd_ps(_mm512_load_ps(p.dz), t0, _mm512_load_ps(p.oz));

  __m512 ar = _mm512_load_ps(p.r), ag = _mm512_load_ps(p.g), ab = _mm512_load_ps(p.b),
         aa = _mm512_load_ps(p.a);
  const __m512 one = _mm512_set1_ps(1), ert = _mm512_set1_ps(k.ert);
  const __m512 scale = _mm512_set1_ps(k.scale), half = _mm512_set1_ps(0.5f);
  const __m512i zero = _mm512_setzero_si512();
  const __m512i mx = _mm512_set1_epi32(br.max_i[0]), my = _mm512_set1_epi32(br.max_i[1]),
                mz = _mm512_set1_epi32(br.max_i[2]);
  const __m512i sx = _mm512_set1_epi32(br.sx), sxy = _mm512_set1_epi32(br.sxy);
  const __m512i mask_v = _mm512_set1_epi32(Bits == 8 ? 0xFF : 0xFFFF);
  constexpr unsigned kShift = 3;
  static_assert(1 << kShift == kMacrocell);
  const __m512i one_i = _mm512_set1_epi32(1), byte = _mm512_set1_epi32(0xFF);
  const __m512i m_x = _mm512_set1_epi32(br.max_m[0]), m_y = _mm512_set1_epi32(br.max_m[1]),
                m_z = _mm512_set1_epi32(br.max_m[2]);
  const __m512i mstride = _mm512_set1_epi32(br.mx), mstride2 = _mm512_set1_epi32(br.mxy);
  const uint16_t* table = k.half_table;
  // Trilinear value at local positions (q), for the lanes in `mask`.
  auto sample_at = [&](__m512 qx, __m512 qy, __m512 qz, __mmask16 mask) {
    __m512i ix = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qx), zero), mx);
    __m512i iy = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qy), zero), my);
    __m512i iz = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qz), zero), mz);
    __m512 wx = _mm512_sub_ps(qx, _mm512_cvtepi32_ps(ix));
    __m512 wy = _mm512_sub_ps(qy, _mm512_cvtepi32_ps(iy));
    __m512 wz = _mm512_sub_ps(qz, _mm512_cvtepi32_ps(iz));
    __m512i idx = _mm512_add_epi32(
        ix, _mm512_add_epi32(_mm512_mullo_epi32(iy, sx), _mm512_mullo_epi32(iz, sxy)));
    // One 32-bit gather fetches a voxel and its +x neighbour (bytes or 16-bit words).
    constexpr int kScale = Bits / 8;
    const __m512i i01 = _mm512_add_epi32(idx, sx), i10 = _mm512_add_epi32(idx, sxy),
                  i11 = _mm512_add_epi32(i10, sx);
    __m512i g00 = _mm512_mask_i32gather_epi32(zero, mask, idx, br.base, kScale);
    __m512i g01 = _mm512_mask_i32gather_epi32(zero, mask, i01, br.base, kScale);
    __m512i g10 = _mm512_mask_i32gather_epi32(zero, mask, i10, br.base, kScale);
    __m512i g11 = _mm512_mask_i32gather_epi32(zero, mask, i11, br.base, kScale);
    auto lerp_x = [&](__m512i g) {
      __m512 a = _mm512_cvtepi32_ps(_mm512_and_si512(g, mask_v));
      __m512 b = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(g, Bits), mask_v));
      return _mm512_fmadd_ps(wx, _mm512_sub_ps(b, a), a);
    };
    __m512 c00 = lerp_x(g00), c01 = lerp_x(g01), c10 = lerp_x(g10), c11 = lerp_x(g11);
    __m512 c0 = _mm512_fmadd_ps(wy, _mm512_sub_ps(c01, c00), c00);
    __m512 c1 = _mm512_fmadd_ps(wy, _mm512_sub_ps(c11, c10), c10);
    return _mm512_fmadd_ps(wz, _mm512_sub_ps(c1, c0), c0);
  };
  // The central-difference gradient in world units, as BrickSampler::gradient and raycast.h.
  auto gradient = [&](__m512 qx, __m512 qy, __m512 qz, __mmask16 mask, __m512& gx, __m512& gy,
                      __m512& gz) {
    const __m512 h = _mm512_set1_ps(0.5f);
    auto diff = [&](__m512 ox, __m512 oy, __m512 oz) {
      return _mm512_mul_ps(h, _mm512_sub_ps(sample_at(_mm512_add_ps(qx, ox), _mm512_add_ps(qy, oy),
                                                       _mm512_add_ps(qz, oz), mask),
                                             sample_at(_mm512_sub_ps(qx, ox), _mm512_sub_ps(qy, oy),
                                                       _mm512_sub_ps(qz, oz), mask)));
    };
    const __m512 z = _mm512_setzero_ps();
    gx = _mm512_mul_ps(diff(one, z, z), _mm512_set1_ps(k.inv_spacing.x));
    gy = _mm512_mul_ps(diff(z, one, z), _mm512_set1_ps(k.inv_spacing.y));
    gz = _mm512_mul_ps(diff(z, z, one), _mm512_set1_ps(k.inv_spacing.z));
  };
  // Gradient opacity: the factor of the gradient's magnitude scales colour and opacity.
  const __m512 gscale = _mm512_set1_ps(k.gradient_scale);
  const __m512 glast = _mm512_set1_ps(float(kGradientEntries - 1));
  auto fade = [&](__m512 gx, __m512 gy, __m512 gz, __mmask16 mask, __m512& r, __m512& g,
                  __m512& b, __m512& a) {
    __m512 len2 = _mm512_fmadd_ps(gx, gx, _mm512_fmadd_ps(gy, gy, _mm512_mul_ps(gz, gz)));
    __m512 len = _mm512_sqrt_ps(len2);
    __m512 at = _mm512_min_ps(_mm512_fmadd_ps(len, gscale, half), glast);
    __m512 f = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), mask, _mm512_cvttps_epi32(at),
                                        k.gradient_factor, 4);
    r = _mm512_mul_ps(r, f), g = _mm512_mul_ps(g, f);
    b = _mm512_mul_ps(b, f), a = _mm512_mul_ps(a, f);
  };
  // Phong with a headlight on the world gradient, as shade() in raycast.h does.
  const __m512 wdx = _mm512_load_ps(p.wx), wdy = _mm512_load_ps(p.wy), wdz = _mm512_load_ps(p.wz);
  auto shade = [&](__m512 gx, __m512 gy, __m512 gz, __m512& r, __m512& g, __m512& b, __m512 a) {
    const __m512 z = _mm512_setzero_ps();
    __m512 len2 = _mm512_fmadd_ps(gx, gx, _mm512_fmadd_ps(gy, gy, _mm512_mul_ps(gz, gz)));
    __mmask16 flat = _mm512_cmp_ps_mask(len2, _mm512_set1_ps(1e-6f), _CMP_LT_OQ);
    __m512 along = _mm512_fmadd_ps(gx, wdx, _mm512_fmadd_ps(gy, wdy, _mm512_mul_ps(gz, wdz)));
    __m512 cosine = _mm512_div_ps(_mm512_abs_ps(along), _mm512_sqrt_ps(len2));
    constexpr float ka = 0.3f, kd = 0.7f, ks = 0.3f;
    __m512 diffuse = _mm512_fmadd_ps(_mm512_set1_ps(kd), cosine, _mm512_set1_ps(ka));
    __m512 c2 = _mm512_mul_ps(cosine, cosine), c4 = _mm512_mul_ps(c2, c2),
           c8 = _mm512_mul_ps(c4, c4), c16 = _mm512_mul_ps(c8, c8);  // shininess 24
    __m512 spec = _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(ks), _mm512_mul_ps(c16, c8)), a);
    diffuse = _mm512_mask_blend_ps(flat, diffuse, _mm512_set1_ps(ka + kd));
    spec = _mm512_mask_blend_ps(flat, spec, z);
    r = _mm512_min_ps(_mm512_fmadd_ps(r, diffuse, spec), a);
    g = _mm512_min_ps(_mm512_fmadd_ps(g, diffuse, spec), a);
    b = _mm512_min_ps(_mm512_fmadd_ps(b, diffuse, spec), a);
  };
  // Lanes still marching: inside their range and not yet opaque.
  live &= _mm512_cmp_ps_mask(aa, ert, _CMP_LT_OQ);
  int64_t taken = 0, skipped = 0;
  for (int i = first; i < last && live; ++i) {
    const __m512i vi = _mm512_set1_epi32(i);
    // To the sample after `at`; lanes past their range stop.
    auto advance_to = [&](int at) {
      live &= _mm512_cmpgt_epi32_mask(k1, _mm512_set1_epi32(at + 1));
      px = _mm512_add_ps(px, dx);
      py = _mm512_add_ps(py, dy);
      pz = _mm512_add_ps(pz, dz);
    };
    auto advance = [&] { advance_to(i); };
    __mmask16 active = live & _mm512_cmple_epi32_mask(k0, vi) & _mm512_cmpgt_epi32_mask(k1, vi);
    __m512i ix = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(px), zero), mx);
    __m512i iy = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(py), zero), my);
    __m512i iz = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(pz), zero), mz);
    if constexpr (Skip) {
      // Samples in macrocells the transfer function hides are skipped without touching voxels.
      __m512i cx = _mm512_min_epi32(_mm512_srli_epi32(_mm512_max_epi32(_mm512_sub_epi32(ix, one_i), zero), kShift), m_x);
      __m512i cy = _mm512_min_epi32(_mm512_srli_epi32(_mm512_max_epi32(_mm512_sub_epi32(iy, one_i), zero), kShift), m_y);
      __m512i cz = _mm512_min_epi32(_mm512_srli_epi32(_mm512_max_epi32(_mm512_sub_epi32(iz, one_i), zero), kShift), m_z);
      __m512i cell = _mm512_add_epi32(
          cx, _mm512_add_epi32(_mm512_mullo_epi32(cy, mstride), _mm512_mullo_epi32(cz, mstride2)));
      __m512i occupied = _mm512_mask_i32gather_epi32(zero, active, cell, br.occupancy, 1);
      __mmask16 looked = active;
      active = _mm512_mask_test_epi32_mask(active, occupied, byte);
      skipped += __builtin_popcount(looked & ~active);
      if (!active) {
        // Every lane here is in an empty macrocell or not yet in its range: jump to the nearest
        // macrocell exit or range start instead of stepping through.
        int n = last - i;
        if (looked) {
          __m512 s = _mm512_min_ps(exit_steps(px, cx, dx, inv_dx),
                                   _mm512_min_ps(exit_steps(py, cy, dy, inv_dy),
                                                 exit_steps(pz, cz, dz, inv_dz)));
          __m512i steps = _mm512_cvtps_epi32(_mm512_roundscale_ps(s, _MM_FROUND_TO_POS_INF |
                                                                         _MM_FROUND_NO_EXC));
          n = std::min(n, _mm512_mask_reduce_min_epi32(looked, steps));
        }
        __mmask16 waiting = live & _mm512_cmpgt_epi32_mask(k0, vi);
        if (waiting) n = std::min(n, _mm512_mask_reduce_min_epi32(waiting, _mm512_sub_epi32(k0, vi)));
        n = std::max(n, 1);
        if (n > 1) {
          // The jumped samples of each looked lane, up to its range's end.
          __m512i left = _mm512_min_epi32(_mm512_set1_epi32(n), _mm512_sub_epi32(k1, vi));
          skipped += _mm512_mask_reduce_add_epi32(looked, left) - __builtin_popcount(looked);
          const __m512 fn = _mm512_set1_ps(float(n - 1));
          px = _mm512_fmadd_ps(dx, fn, px);
          py = _mm512_fmadd_ps(dy, fn, py);
          pz = _mm512_fmadd_ps(dz, fn, pz);
          i += n - 1;
          advance_to(i);
          continue;
        }
        advance();
        continue;
      }
    }
    taken += __builtin_popcount(active);
    __m512 value = sample_at(px, py, pz, active);
    __m512i entry = _mm512_cvttps_epi32(_mm512_fmadd_ps(value, scale, half));
    // Half-precision entries, (r, g) and (b, a) in one 32-bit word each: two gathers, not four.
    __m512i ba = _mm512_mask_i32gather_epi32(zero, active, entry, table + 2, 8);
    __m512 sa = _mm512_cvtph_ps(_mm512_cvtepi32_epi16(_mm512_srli_epi32(ba, 16)));
    __mmask16 hit = active & _mm512_cmp_ps_mask(sa, _mm512_setzero_ps(), _CMP_GT_OQ);
    if (hit) {
      __m512i rg = _mm512_mask_i32gather_epi32(zero, hit, entry, table, 8);
      __m512 sr = _mm512_cvtph_ps(_mm512_cvtepi32_epi16(rg));
      __m512 sg = _mm512_cvtph_ps(_mm512_cvtepi32_epi16(_mm512_srli_epi32(rg, 16)));
      __m512 sb = _mm512_cvtph_ps(_mm512_cvtepi32_epi16(ba));
      if constexpr (G != 0) {
        __m512 gx, gy, gz;
        gradient(px, py, pz, hit, gx, gy, gz);
        if constexpr ((G & kGradientOpacity) != 0) fade(gx, gy, gz, hit, sr, sg, sb, sa);
        if constexpr ((G & kShade) != 0) shade(gx, gy, gz, sr, sg, sb, sa);
      }
      __m512 t = _mm512_sub_ps(one, aa);
      ar = _mm512_mask3_fmadd_ps(t, sr, ar, hit);
      ag = _mm512_mask3_fmadd_ps(t, sg, ag, hit);
      ab = _mm512_mask3_fmadd_ps(t, sb, ab, hit);
      aa = _mm512_mask3_fmadd_ps(t, sa, aa, hit);
      live &= _mm512_cmp_ps_mask(aa, ert, _CMP_LT_OQ);
    }
    advance();
  }
  _mm512_store_ps(p.r, ar);
  _mm512_store_ps(p.g, ag);
  _mm512_store_ps(p.b, ab);
  _mm512_store_ps(p.a, aa);
  return {taken, skipped};
}

}  // namespace

void half_table(const SampleTable& table, std::vector<uint16_t>& out) {
  out.resize(table.entries.size() * 4 + 16);
  const float* src = &table.entries[0].r;
  size_t n = table.entries.size() * 4;
  for (size_t i = 0; i < n; i += 16) {
    __mmask16 m = __mmask16(n - i >= 16 ? 0xFFFF : (1u << (n - i)) - 1);
    __m512 v = _mm512_maskz_loadu_ps(m, src + i);
    _mm256_mask_storeu_epi16(out.data() + i, m, _mm512_cvtps_ph(v, _MM_FROUND_TO_NEAREST_INT));
  }
}

template <int G>
PacketCount march_any(const PacketBrick& brick, const KernelParams& k, Packet& p) {
  if (brick.dense)
    return brick.bits == 8 ? march<8, false, G>(brick, k, p) : march<16, false, G>(brick, k, p);
  return brick.bits == 8 ? march<8, true, G>(brick, k, p) : march<16, true, G>(brick, k, p);
}

PacketCount march_packet_composite(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                   int use) {
  switch (use) {
    case 0: return march_any<0>(brick, k, p);
    case kShade: return march_any<kShade>(brick, k, p);
    case kGradientOpacity: return march_any<kGradientOpacity>(brick, k, p);
    default: return march_any<kShade | kGradientOpacity>(brick, k, p);
  }
}

}  // namespace ra
