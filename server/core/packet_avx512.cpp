// The AVX-512 packet kernel. Built with AVX-512 code generation for this file only and chosen at
// run time, so one binary runs everywhere and uses AVX-512 where the CPU has it.
#include <immintrin.h>

#include <algorithm>
#include <bit>

#include "packet.h"

namespace ra {

bool packets_avx512() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512dq");
}

namespace {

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
  const __m512i byte = _mm512_set1_epi32(0xFF);
  const uint16_t* table = k.half_table;
  const __m512i shown_first = _mm512_set1_epi32(k.shown_first);
  const __m512i shown_end = _mm512_set1_epi32(k.shown_last == INT_MAX ? INT_MAX : k.shown_last + 1);
  // Byte x of each 32-bit lane, zero-extended: one shuffle where a shift and a mask take two.
  auto byte_of = [&](__m512i v, int x) {
    if (x == 0) return _mm512_and_si512(v, byte);
    if (x == 3) return _mm512_srli_epi32(v, 24);
    // Within each 128-bit lane, dword d takes byte 4d + x and zeroes the rest.
    const __m512i pick = _mm512_or_si512(_mm512_set4_epi32(12, 8, 4, 0),
                                         _mm512_set1_epi32(int(0x80808000u) | x));
    return _mm512_shuffle_epi8(v, pick);
  };
  const __m512 eighth = _mm512_set1_ps(1.f / kMacrocell);
  const __m512 minus_eighth = _mm512_set1_ps(-1.f / kMacrocell);
  auto last_cell = [&](int a) {
    return _mm512_set1_ps(
        float(std::min(br.max_m[a], std::max(br.max_i[a] - 1, 0) / kMacrocell)));
  };
  const __m512 last_mx = last_cell(0), last_my = last_cell(1), last_mz = last_cell(2);
  const __m512 cells_x = _mm512_set1_ps(float(br.mx)), cells_xy = _mm512_set1_ps(float(br.mxy));
  // The linear macrocell index of each lane's sample f (counted from `first`), in floats: per
  // axis (q - 1) / 8 is exact, and its floor, clamped, is BrickSampler::macrocell's.
  auto cell_axis = [&](__m512 q, __m512 last_m) {
    __m512 m = _mm512_fmadd_ps(q, eighth, minus_eighth);
    m = _mm512_min_ps(_mm512_max_ps(m, _mm512_setzero_ps()), last_m);
    return _mm512_roundscale_ps(m, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  };
  auto cell_at = [&](__m512 f) {
    return _mm512_fmadd_ps(
        cell_axis(_mm512_fmadd_ps(dz, f, pz), last_mz), cells_xy,
        _mm512_fmadd_ps(cell_axis(_mm512_fmadd_ps(dy, f, py), last_my), cells_x,
                        cell_axis(_mm512_fmadd_ps(dx, f, px), last_mx)));
  };
  // Per axis, the sample (fractional, counted from `first`) where each lane leaves its
  // macrocell from sample f, and the samples a macrocell spans; huge and none where the ray runs
  // parallel. Macrocell m spans stored coordinates [8m + 1, 8m + 9).
  struct Crossing {
    __m512 at, every;
  };
  auto crossing = [&](__m512 f, __m512 d, __m512 inv, __m512 o, __m512 last_m) {
    const __m512 q = _mm512_fmadd_ps(d, f, o), edge = _mm512_set1_ps(float(kMacrocell));
    const __mmask16 forward = _mm512_cmp_ps_mask(d, _mm512_setzero_ps(), _CMP_GT_OQ);
    const __mmask16 moving = forward | _mm512_cmp_ps_mask(d, _mm512_setzero_ps(), _CMP_LT_OQ);
    const __m512 lower = _mm512_fmadd_ps(cell_axis(q, last_m), edge, one);
    const __m512 to = _mm512_mask_add_ps(lower, forward, lower, edge);
    return Crossing{
        _mm512_mask_blend_ps(moving, _mm512_set1_ps(1e9f),
                             _mm512_fmadd_ps(_mm512_sub_ps(to, q), inv, f)),
        _mm512_maskz_mul_ps(moving, edge, _mm512_abs_ps(inv))};
  };
  // Word j < 16 of pick_rg takes lane j's r, word 16 + j its g (lanes 0-7 from the low gather,
  // 8-15 from the high one); pick_ba likewise b and a.
  const __m512i pick_rg = _mm512_set_epi16(
      61, 57, 53, 49, 45, 41, 37, 33, 29, 25, 21, 17, 13, 9, 5, 1,
      60, 56, 52, 48, 44, 40, 36, 32, 28, 24, 20, 16, 12, 8, 4, 0);
  const __m512i pick_ba = _mm512_add_epi16(pick_rg, _mm512_set1_epi16(2));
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
      __m512 a, b;
      if constexpr (Bits == 8) {
        a = _mm512_cvtepi32_ps(byte_of(g, 0));
        b = _mm512_cvtepi32_ps(byte_of(g, 1));
      } else {
        a = _mm512_cvtepi32_ps(_mm512_and_si512(g, mask_v));
        b = _mm512_cvtepi32_ps(_mm512_srli_epi32(g, 16));
      }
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
  // 8-bit voxels with a gradient: a 32-bit gather from x - 1 fetches four voxels of a row,
  // x - 1 .. x + 2, as many as the sample and its two x-neighbours need, so 12 rows give the
  // sample and its six neighbours where seven trilinear samples would gather 28. `lanes`: those
  // whose rows lie in the brick (all but samples rounded off its cells); the others take the
  // trilinear samples.
  constexpr bool kRows = Bits == 8 && G != 0;
  struct Rows {
    __m512i idx;
    __m512 wx, wy, wz;
    __mmask16 lanes;
    __m512 f[4][4];  // voxels x - 1 .. x + 2 of rows (y, z), (y + 1, z), (y, z + 1), (y + 1, z + 1)
  };
  auto row_at = [&](const Rows& r, int oy, int oz, __mmask16 mask) {
    const __m512i at = _mm512_add_epi32(r.idx, _mm512_set1_epi32(oy * br.sx + oz * br.sxy - 1));
    return _mm512_mask_i32gather_epi32(zero, mask, at, br.base, 1);
  };
  auto voxel = [&](__m512i row, int x) {  // voxel x - 1 + x of a gathered row
    return _mm512_cvtepi32_ps(byte_of(row, x));
  };
  auto lerp = [](__m512 w, __m512 a, __m512 b) {
    return _mm512_fmadd_ps(w, _mm512_sub_ps(b, a), a);
  };
  // Bilinear in y and z of the x-interpolated rows (y, z), (y + 1, z), (y, z + 1), (y + 1, z + 1).
  auto bilinear = [&](const Rows& r, __m512 a, __m512 b, __m512 c, __m512 d) {
    return lerp(r.wz, lerp(r.wy, a, b), lerp(r.wy, c, d));
  };
  auto rows_at = [&](__m512 qx, __m512 qy, __m512 qz, __mmask16 mask) {
    Rows r;
    const __m512i ix = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qx), zero), mx);
    const __m512i iy = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qy), zero), my);
    const __m512i iz = _mm512_min_epi32(_mm512_max_epi32(_mm512_cvttps_epi32(qz), zero), mz);
    r.wx = _mm512_sub_ps(qx, _mm512_cvtepi32_ps(ix));
    r.wy = _mm512_sub_ps(qy, _mm512_cvtepi32_ps(iy));
    r.wz = _mm512_sub_ps(qz, _mm512_cvtepi32_ps(iz));
    r.idx = _mm512_add_epi32(
        ix, _mm512_add_epi32(_mm512_mullo_epi32(iy, sx), _mm512_mullo_epi32(iz, sxy)));
    // Rows y - 1 .. y + 2 and z - 1 .. z + 2, voxels x - 1 .. x + 2: 1 <= i < max_i per axis.
    r.lanes = mask & _mm512_cmpgt_epi32_mask(ix, zero) & _mm512_cmplt_epi32_mask(ix, mx) &
              _mm512_cmpgt_epi32_mask(iy, zero) & _mm512_cmplt_epi32_mask(iy, my) &
              _mm512_cmpgt_epi32_mask(iz, zero) & _mm512_cmplt_epi32_mask(iz, mz);
    for (int n = 0; n < 4; ++n) {
      const __m512i row = row_at(r, n & 1, n >> 1, r.lanes);
      for (int x = 0; x < 4; ++x) r.f[n][x] = voxel(row, x);
    }
    return r;
  };
  // The sample's trilinear value from its rows.
  auto rows_value = [&](const Rows& r) {
    return bilinear(r, lerp(r.wx, r.f[0][1], r.f[0][2]), lerp(r.wx, r.f[1][1], r.f[1][2]),
                    lerp(r.wx, r.f[2][1], r.f[2][2]), lerp(r.wx, r.f[3][1], r.f[3][2]));
  };
  // The gradient as `gradient` takes it, from the rows and 8 more, for the lanes in mask.
  auto rows_gradient = [&](const Rows& r, __mmask16 mask, __m512& gx, __m512& gy, __m512& gz) {
    auto at = [&](int o, int n) { return lerp(r.wx, r.f[n][o], r.f[n][o + 1]); };
    auto far_row = [&](int oy, int oz) {
      const __m512i row = row_at(r, oy, oz, mask);
      return lerp(r.wx, voxel(row, 1), voxel(row, 2));
    };
    const __m512 c[4] = {at(1, 0), at(1, 1), at(1, 2), at(1, 3)};
    const __m512 h = _mm512_set1_ps(0.5f);
    const __m512 x1 = bilinear(r, at(2, 0), at(2, 1), at(2, 2), at(2, 3));
    const __m512 x0 = bilinear(r, at(0, 0), at(0, 1), at(0, 2), at(0, 3));
    const __m512 y1 = bilinear(r, c[1], far_row(2, 0), c[3], far_row(2, 1));
    const __m512 y0 = bilinear(r, far_row(-1, 0), c[0], far_row(-1, 1), c[2]);
    const __m512 z1 = bilinear(r, c[2], c[3], far_row(0, 2), far_row(1, 2));
    const __m512 z0 = bilinear(r, far_row(0, -1), far_row(1, -1), c[0], c[1]);
    gx = _mm512_mul_ps(_mm512_mul_ps(h, _mm512_sub_ps(x1, x0)), _mm512_set1_ps(k.inv_spacing.x));
    gy = _mm512_mul_ps(_mm512_mul_ps(h, _mm512_sub_ps(y1, y0)), _mm512_set1_ps(k.inv_spacing.y));
    gz = _mm512_mul_ps(_mm512_mul_ps(h, _mm512_sub_ps(z1, z0)), _mm512_set1_ps(k.inv_spacing.z));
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
  // Lanes not yet opaque; `end`: each lane's sample past the last it accounts for (its range's
  // end, or the sample after the one that made it opaque).
  __mmask16 open = live & _mm512_cmp_ps_mask(aa, ert, _CMP_LT_OQ);
  __m512i end = _mm512_mask_blend_epi32(open, k0, k1);
  int64_t taken = 0;
  // The samples in chunks of 64. First which samples each lane takes: those in its range and,
  // with Skip, in a macrocell the transfer function shows, found crossing macrocells: each step
  // looks up one macrocell per lane and covers the lane's samples in it. They are bits of two
  // vectors of 64-bit masks, lanes 0-7 and 8-15, bit j for sample c + j. Then the samples some
  // lane takes, one by one.
  constexpr int kChunk = 64;
  const __m512i first_i = _mm512_set1_epi32(first);
  const __m512i one64 = _mm512_set1_epi64(1);
  auto mark = [&](__m512i& bits, __mmask8 lanes, __m256i at, __m256i count) {
    const __m512i ones =
        _mm512_sub_epi64(_mm512_sllv_epi64(one64, _mm512_cvtepu32_epi64(count)), one64);
    bits = _mm512_mask_or_epi64(bits, lanes, bits,
                                _mm512_sllv_epi64(ones, _mm512_cvtepu32_epi64(at)));
  };
  // Each lane's first sample not yet looked at, counted from `first`, and where it next crosses
  // a macrocell's face on each axis. The crossings are estimates that only cut runs: which
  // macrocells a run's samples are in comes exactly from its first and last sample.
  __m512 next = _mm512_cvtepi32_ps(_mm512_sub_epi32(k0, first_i));
  Crossing cx{}, cy{}, cz{};
  if constexpr (Skip) {
    const __m512 one_over = _mm512_set1_ps(1);
    cx = crossing(next, dx, _mm512_div_ps(one_over, dx), px, last_mx);
    cy = crossing(next, dy, _mm512_div_ps(one_over, dy), py, last_my);
    cz = crossing(next, dz, _mm512_div_ps(one_over, dz), pz, last_mz);
  }
  const __m512 k1_f = _mm512_cvtepi32_ps(_mm512_sub_epi32(k1, first_i));
  for (int c = first; c < last && open; c += kChunk) {
    const __m512 ends = _mm512_min_ps(k1_f, _mm512_set1_ps(float(c + kChunk - first)));
    const __m512i chunk = _mm512_set1_epi32(c - first);
    __m512i low = zero, high = zero;
    for (__mmask16 todo = open & _mm512_cmp_ps_mask(next, ends, _CMP_LT_OQ); todo;
         todo &= _mm512_cmp_ps_mask(next, ends, _CMP_LT_OQ)) {
      __m512 stop = ends;
      __mmask16 takes = todo;
      if constexpr (Skip) {
        // The run: up to the first sample past the nearest crossing, at least one sample.
        const __m512 cross =
            _mm512_roundscale_ps(_mm512_min_ps(cx.at, _mm512_min_ps(cy.at, cz.at)),
                                 _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC);
        stop = _mm512_min_ps(_mm512_max_ps(cross, _mm512_add_ps(next, one)), ends);
        // Taken if its first sample's macrocell shows, or if its last is in another one.
        const __m512 cell = cell_at(next);
        const __m512i occupied =
            _mm512_mask_i32gather_epi32(zero, todo, _mm512_cvttps_epi32(cell), br.occupancy, 1);
        takes = _mm512_mask_test_epi32_mask(todo, occupied, byte) |
                _mm512_mask_cmp_ps_mask(todo, cell, cell_at(_mm512_sub_ps(stop, one)),
                                        _CMP_NEQ_UQ);
        auto pass = [&](Crossing& a) {
          a.at = _mm512_mask_add_ps(a.at, _mm512_mask_cmp_ps_mask(todo, a.at, stop, _CMP_LE_OQ),
                                    a.at, a.every);
        };
        pass(cx), pass(cy), pass(cz);
      }
      const __m512i from = _mm512_cvttps_epi32(next);
      const __m512i at = _mm512_sub_epi32(from, chunk);
      const __m512i run = _mm512_sub_epi32(_mm512_cvttps_epi32(stop), from);
      mark(low, __mmask8(takes), _mm512_castsi512_si256(at), _mm512_castsi512_si256(run));
      mark(high, __mmask8(takes >> 8), _mm512_extracti64x4_epi64(at, 1),
           _mm512_extracti64x4_epi64(run, 1));
      next = _mm512_mask_mov_ps(next, todo, stop);
    }
    uint64_t any = uint64_t(_mm512_reduce_or_epi64(_mm512_or_si512(low, high)));
    for (; any; any &= any - 1) {
      const int j = std::countr_zero(any), i = c + j;
      // The loads of lanes that turned opaque in this chunk go on: their masks do not wait
      // for the compositing, so the core overlaps one sample's loads with the next's.
      const __m512i bit = _mm512_set1_epi64(int64_t(1) << j);
      const __mmask16 load = _mm512_kunpackb(_mm512_test_epi64_mask(high, bit),
                                             _mm512_test_epi64_mask(low, bit));
      const __mmask16 active = load & open;
      if (!active) continue;
      taken += __builtin_popcount(active);
      const __m512 fj = _mm512_set1_ps(float(i - first));
      const __m512 qx = _mm512_fmadd_ps(dx, fj, px), qy = _mm512_fmadd_ps(dy, fj, py),
                   qz = _mm512_fmadd_ps(dz, fj, pz);
      __m512 value;
      [[maybe_unused]] Rows rows;
      if constexpr (kRows) {
        rows = rows_at(qx, qy, qz, load);
        value = rows_value(rows);
        if (const __mmask16 off = load & ~rows.lanes)
          value = _mm512_mask_mov_ps(value, off, sample_at(qx, qy, qz, off));
      } else {
        value = sample_at(qx, qy, qz, load);
      }
      __m512i entry = _mm512_cvttps_epi32(_mm512_fmadd_ps(value, scale, half));
      // Only the lanes whose entries the table shows anything for look them up: a step in which
      // no open lane does adds nothing. Half-precision entries of 8 bytes, (r, g, b, a): two
      // 64-bit gathers of 8 lanes fetch them all, as many loads as one 32-bit gather of 16; two
      // permutes sort out the channels.
      const __mmask16 looks = _mm512_mask_cmpge_epi32_mask(load, entry, shown_first) &
                              _mm512_cmplt_epi32_mask(entry, shown_end);
      if (!(looks & open)) continue;
      __m512i lo = _mm512_mask_i32gather_epi64(zero, __mmask8(looks),
                                               _mm512_castsi512_si256(entry), table, 8);
      __m512i hi = _mm512_mask_i32gather_epi64(zero, __mmask8(looks >> 8),
                                               _mm512_extracti64x4_epi64(entry, 1), table, 8);
      __m512i ba = _mm512_permutex2var_epi16(lo, pick_ba, hi);
      __m512 sa = _mm512_cvtph_ps(_mm512_extracti64x4_epi64(ba, 1));
      const __mmask16 shows = load & _mm512_cmp_ps_mask(sa, _mm512_setzero_ps(), _CMP_GT_OQ);
      const __mmask16 hit = shows & open;
      if constexpr (G != 0)
        if (!hit) continue;
      __m512i rg = _mm512_permutex2var_epi16(lo, pick_rg, hi);
      __m512 sr = _mm512_cvtph_ps(_mm512_castsi512_si256(rg));
      __m512 sg = _mm512_cvtph_ps(_mm512_extracti64x4_epi64(rg, 1));
      __m512 sb = _mm512_cvtph_ps(_mm512_castsi512_si256(ba));
      if constexpr (G != 0) {
        __m512 gx, gy, gz;
        if constexpr (kRows) {
          rows_gradient(rows, shows & rows.lanes, gx, gy, gz);
          if (const __mmask16 off = shows & ~rows.lanes) {
            __m512 ox, oy, oz;
            gradient(qx, qy, qz, off, ox, oy, oz);
            gx = _mm512_mask_mov_ps(gx, off, ox);
            gy = _mm512_mask_mov_ps(gy, off, oy);
            gz = _mm512_mask_mov_ps(gz, off, oz);
          }
        } else {
          gradient(qx, qy, qz, shows, gx, gy, gz);
        }
        if constexpr ((G & kGradientOpacity) != 0) fade(gx, gy, gz, shows, sr, sg, sb, sa);
        if constexpr ((G & kShade) != 0) shade(gx, gy, gz, sr, sg, sb, sa);
      }
      __m512 t = _mm512_sub_ps(one, aa);
      ar = _mm512_mask3_fmadd_ps(t, sr, ar, hit);
      ag = _mm512_mask3_fmadd_ps(t, sg, ag, hit);
      ab = _mm512_mask3_fmadd_ps(t, sb, ab, hit);
      aa = _mm512_mask3_fmadd_ps(t, sa, aa, hit);
      const __mmask16 still = _mm512_mask_cmp_ps_mask(open, aa, ert, _CMP_LT_OQ);
      end = _mm512_mask_mov_epi32(end, open & ~still, _mm512_set1_epi32(i + 1));
      open = still;
      if (!open) break;
    }
  }
  // Every sample of a lane up to its end is taken or known transparent.
  const int64_t accounted = _mm512_mask_reduce_add_epi32(live, _mm512_sub_epi32(end, k0));
  const int64_t skipped = accounted - taken;
  _mm512_store_ps(p.r, ar);
  _mm512_store_ps(p.g, ag);
  _mm512_store_ps(p.b, ab);
  _mm512_store_ps(p.a, aa);
  return {taken, skipped};
}

}  // namespace

template <int G>
PacketCount march_any(const PacketBrick& brick, const KernelParams& k, Packet& p) {
  if (brick.dense)
    return brick.bits == 8 ? march<8, false, G>(brick, k, p) : march<16, false, G>(brick, k, p);
  return brick.bits == 8 ? march<8, true, G>(brick, k, p) : march<16, true, G>(brick, k, p);
}

PacketCount march_packet_avx512(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                int use) {
  switch (use) {
    case 0: return march_any<0>(brick, k, p);
    case kShade: return march_any<kShade>(brick, k, p);
    case kGradientOpacity: return march_any<kGradientOpacity>(brick, k, p);
    default: return march_any<kShade | kGradientOpacity>(brick, k, p);
  }
}

}  // namespace ra
