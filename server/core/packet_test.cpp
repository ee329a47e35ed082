// The packet kernels against each other, packet by packet: the AVX2 kernel does the AVX-512
// kernel's arithmetic in the same order, so on a CPU with both their results agree (within
// 1e-5), for every SampleUse combination, 8- and 16-bit voxels, dense bricks and bricks with
// empty macrocells. (Against the scalar kernel, through whole frames: renderer_test and
// features_test, on whichever kernel the CPU runs.)
#include <gtest/gtest.h>

#include <climits>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "packet.h"
#include "transfer_function.h"

namespace ra {
namespace {

constexpr int kStored = 34;  // a brick of 32 cells a side with its ghost layers: 4 macrocells

struct TestBrick {
  std::vector<uint8_t> voxels;
  std::vector<uint8_t> occupancy;
  PacketBrick brick;
};

// Smooth values with some noise, in `bits`; every third macrocell empty unless dense.
TestBrick test_brick(int bits, bool dense) {
  TestBrick t;
  const int n = kStored, bytes = bits / 8, vmax = bits == 8 ? 255 : 4095;
  t.voxels.assign(size_t(n) * n * n * bytes + 4, 0);
  std::mt19937 rng(7);
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const double v = 0.5 + 0.3 * std::sin(x * 0.3) * std::cos(y * 0.2) + 0.15 * std::sin(z * 0.4) +
                         0.05 * double(rng() % 1000) / 1000.0;
        const int value = std::clamp(int(v * vmax), 0, vmax);
        const size_t i = (size_t(z) * n + y) * n + x;
        if (bits == 8)
          t.voxels[i] = uint8_t(value);
        else
          std::memcpy(&t.voxels[2 * i], &value, 2);
      }
  const int m = 4;
  t.occupancy.assign(size_t(m) * m * m + 4, 1);
  if (!dense)
    for (size_t i = 0; i < size_t(m) * m * m; i += 3) t.occupancy[i] = 0;
  t.brick = {t.voxels.data(), bits, n, n * n, {n - 2, n - 2, n - 2}, t.occupancy.data(),
             m, m * m, {m - 1, m - 1, m - 1}, dense};
  return t;
}

// A frame's constants for the kernels, as Renderer::begin makes them (k points into the tables).
struct TestParams {
  SampleTable table;
  std::vector<uint16_t> halves;
  KernelParams k;
  TestParams(const TransferFunction& tf, int bits, float step, float ert)
      : table(build_sample_table(tf, bits, bits == 8 ? 255 : 4095, step, 1)) {
    half_table(table, halves);
    k.table = table.entries.data();
    k.half_table = halves.data();
    shown_entries(halves, k);
    k.scale = table.scale;
    k.step = step;
    k.inv_step = 1 / step;
    k.ert = ert;
    k.gradient_factor = table.gradient_factor.data();
    k.gradient_scale = table.gradient_scale;
  }
  TestParams(const TestParams&) = delete;
};

// 16 rays across the brick from random points of its near face, each sample inside its cells
// (as the renderer's brick intervals keep them), some of them already partly opaque, one lane
// idle.
Packet test_packet(std::mt19937& rng, float step) {
  std::uniform_real_distribution<float> u(0, 1);
  Packet p{};
  for (int l = 0; l < kPacketWidth; ++l) {
    const float o[3] = {1 + 32 * u(rng), 1 + 32 * u(rng), 1};
    float d[3] = {u(rng) - 0.5f, u(rng) - 0.5f, 0.5f + u(rng)};
    const float len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    float exit = 1e9f;  // where the ray leaves the cells [1, 33] on some axis
    for (int a = 0; a < 3; ++a) {
      d[a] /= len;
      if (d[a] != 0) exit = std::min(exit, ((d[a] > 0 ? 33 : 1) - o[a]) / d[a]);
    }
    p.ox[l] = o[0], p.oy[l] = o[1], p.oz[l] = o[2];
    p.dx[l] = d[0], p.dy[l] = d[1], p.dz[l] = d[2];
    p.wx[l] = d[0], p.wy[l] = d[1], p.wz[l] = d[2];
    const int samples = int(exit / step);
    p.k0[l] = std::min(int(rng() % 8), samples);
    p.k1[l] = l == 5 ? p.k0[l] : samples;
    const float a = l % 4 == 0 ? 0.5f : 0;
    p.r[l] = p.g[l] = p.b[l] = a * 0.5f, p.a[l] = a;
  }
  return p;
}

TEST(PacketKernels, TheAvx2KernelMatchesTheAvx512Kernel) {
  if (!packets_avx512() || !packets_avx2()) GTEST_SKIP() << "this CPU has not both AVX-512 and AVX2";
  for (int bits : {8, 16})
    for (bool dense : {true, false}) {
      TestBrick t = test_brick(bits, dense);
      auto tf = transfer_function_preset("viridis", bits == 8 ? 255 : 4095);
      ASSERT_TRUE(tf.ok());
      tf->gradient_opacity = {{0, 0.2f}, {40, 1}};
      const float step = 0.5f;
      const TestParams params(*tf, bits, step, 0.95f);
      const KernelParams& k = params.k;
      std::mt19937 rng(11);
      for (int use : {0, int(kShade), int(kGradientOpacity), int(kShade | kGradientOpacity)})
        for (int n = 0; n < 50; ++n) {
          Packet a = test_packet(rng, step), b = a;
          const PacketCount ca = march_packet_avx2(t.brick, k, a, use);
          const PacketCount cb = march_packet_avx512(t.brick, k, b, use);
          const std::string what = std::to_string(bits) + " bits" + (dense ? " dense" : " sparse") +
                                   " use " + std::to_string(use) + " packet " + std::to_string(n);
          // The same arithmetic in the same order should give the same bits; the test asks
          // for far less than a level of 8 bits, and a sample or two in the counts.
          ASSERT_NEAR(double(ca.taken), double(cb.taken), 2) << what;
          ASSERT_NEAR(double(ca.skipped), double(cb.skipped), 2) << what;
          ASSERT_GT(ca.taken, 0) << what;
          for (int l = 0; l < kPacketWidth; ++l) {
            ASSERT_NEAR(a.r[l], b.r[l], 1e-5) << what << " lane " << l;
            ASSERT_NEAR(a.g[l], b.g[l], 1e-5) << what << " lane " << l;
            ASSERT_NEAR(a.b[l], b.b[l], 1e-5) << what << " lane " << l;
            ASSERT_NEAR(a.a[l], b.a[l], 1e-5) << what << " lane " << l;
          }
        }
    }
}

// A sample whose table entry is transparent adds nothing, so the kernels look up only the entries
// shown_entries finds opaque: the same picture and counts as looking up every entry, and with no
// entry shown, nothing is composited (the samples are still taken, as the scalar kernel's are).
TEST(PacketKernels, OnlyTheEntriesTheTableShowsAreLookedUp) {
  if (!packets_supported()) GTEST_SKIP() << "this CPU has no packet kernel";
  for (int bits : {8, 16})
    for (bool dense : {true, false}) {
      TestBrick t = test_brick(bits, dense);
      const float top = bits == 8 ? 255 : 4095;
      TransferFunction tf;
      tf.opacity = {{0, 0}, {0.4f * top, 0}, {0.5f * top, 0.6f}, {0.6f * top, 0}, {top, 0}};
      tf.color = {{0, 1, 0.5f, 0}, {top, 0, 0.5f, 1}};
      tf.gradient_opacity = {{0, 0.2f}, {40, 1}};
      const float step = 0.5f;
      const TestParams params(tf, bits, step, 0.95f);
      const KernelParams& k = params.k;
      const std::vector<uint16_t>& h = params.halves;
      const std::string kind = std::to_string(bits) + " bits" + (dense ? " dense" : " sparse");
      ASSERT_LT(0, k.shown_first) << kind;
      ASSERT_LT(k.shown_first, k.shown_last) << kind;
      ASSERT_LT(k.shown_last, int(params.table.entries.size()) - 1) << kind;
      EXPECT_EQ(h[4 * size_t(k.shown_first - 1) + 3], 0) << kind;
      EXPECT_NE(h[4 * size_t(k.shown_first) + 3], 0) << kind;
      EXPECT_NE(h[4 * size_t(k.shown_last) + 3], 0) << kind;
      EXPECT_EQ(h[4 * size_t(k.shown_last + 1) + 3], 0) << kind;
      KernelParams every = k, none = k;
      every.shown_first = 0, every.shown_last = INT_MAX;
      none.shown_first = int(params.table.entries.size()), none.shown_last = -1;
      std::mt19937 rng(5);
      for (int use : {0, int(kShade), int(kGradientOpacity), int(kShade | kGradientOpacity)})
        for (int n = 0; n < 50; ++n) {
          const std::string what = kind + " use " + std::to_string(use) + " packet " + std::to_string(n);
          const Packet start = test_packet(rng, step);
          Packet a = start, b = start, c = start;
          const PacketCount ca = march_packet_composite(t.brick, k, a, use);
          const PacketCount cb = march_packet_composite(t.brick, every, b, use);
          const PacketCount cc = march_packet_composite(t.brick, none, c, use);
          ASSERT_EQ(ca.taken, cb.taken) << what;
          ASSERT_EQ(ca.skipped, cb.skipped) << what;
          ASSERT_GT(cc.taken, 0) << what;
          for (int l = 0; l < kPacketWidth; ++l) {
            ASSERT_EQ(a.r[l], b.r[l]) << what << " lane " << l;
            ASSERT_EQ(a.g[l], b.g[l]) << what << " lane " << l;
            ASSERT_EQ(a.b[l], b.b[l]) << what << " lane " << l;
            ASSERT_EQ(a.a[l], b.a[l]) << what << " lane " << l;
            ASSERT_EQ(c.a[l], start.a[l]) << what << " lane " << l;
            ASSERT_EQ(c.r[l], start.r[l]) << what << " lane " << l;
          }
        }
    }
}

// On any CPU with a packet kernel: the kernel this CPU runs composites a packet as it should —
// idle lanes untouched, every lane's opacity only growing, a lane that started opaque past the
// early-termination opacity left as it was, and every sample of a lane either taken or skipped.
TEST(PacketKernels, IdleAndOpaqueLanesAreLeftAlone) {
  if (!packets_supported()) GTEST_SKIP() << "this CPU has no packet kernel";
  TestBrick t = test_brick(8, false);
  auto tf = transfer_function_preset("viridis", 255);
  ASSERT_TRUE(tf.ok());
  const TestParams params(*tf, 8, 0.5f, 0.4f);  // below the 0.5 some lanes start at
  const KernelParams& k = params.k;
  std::mt19937 rng(3);
  for (int n = 0; n < 50; ++n) {
    Packet p = test_packet(rng, 0.5f), before = p;
    const PacketCount c = march_packet_composite(t.brick, k, p, 0);
    int64_t samples = 0;
    for (int l = 0; l < kPacketWidth; ++l) {
      if (before.a[l] >= k.ert || before.k0[l] >= before.k1[l]) {
        EXPECT_EQ(p.a[l], before.a[l]) << l;
        EXPECT_EQ(p.r[l], before.r[l]) << l;
        continue;
      }
      EXPECT_GE(p.a[l], before.a[l]) << l;
      EXPECT_LE(p.a[l], 1.f) << l;
      samples += before.k1[l] - before.k0[l];
    }
    EXPECT_LE(c.taken + c.skipped, samples);  // fewer where a lane turned opaque
    EXPECT_GT(c.taken, 0);
  }
}

}  // namespace
}  // namespace ra
