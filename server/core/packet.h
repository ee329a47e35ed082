// Ray packets: 16 rays marched together through one brick (thesis chapter 4's locality, plus
// SIMD): AVX-512's 16 lanes, or AVX2's 8 twice, whichever the CPU has. The scalar
// kernel in raycast.h stays the reference; the packet kernels take the same samples at the same
// t, do the same arithmetic in the same order as each other, and give the scalar kernel's
// picture within 1/255.
#pragma once

#include <cstdint>
#include <vector>

#include "raycast.h"

namespace ra {

constexpr int kPacketWidth = 16;

// 16 rays through one brick, structure of arrays. Origins are in the brick's local voxel
// coordinates (relative to BrickSampler::origin); lanes with k0 >= k1 are idle.
struct alignas(64) Packet {
  float ox[kPacketWidth], oy[kPacketWidth], oz[kPacketWidth];
  float dx[kPacketWidth], dy[kPacketWidth], dz[kPacketWidth];
  float wx[kPacketWidth], wy[kPacketWidth], wz[kPacketWidth];  // unit world direction (shading)
  int32_t k0[kPacketWidth], k1[kPacketWidth];
  float r[kPacketWidth], g[kPacketWidth], b[kPacketWidth], a[kPacketWidth];
};

struct PacketBrick {
  const uint8_t* base;  // stored voxels; readable 4 bytes past the last voxel
  int bits;             // 8 or 16
  int sx, sxy;
  int max_i[3];
  // Empty-space skipping: one byte per macrocell, non-zero where the transfer function shows
  // something (readable 4 bytes past the end); samples in empty macrocells are not taken.
  const uint8_t* occupancy;
  int mx, mxy;          // macrocell strides
  int max_m[3];         // largest macrocell index per axis
  bool dense;           // no empty macrocell: take every sample without looking
};

// True if this CPU runs a packet kernel: AVX-512 (F, BW, DQ), or AVX2 with FMA and F16C.
bool packets_supported();

// The sample table in half precision, four values per entry, as the packet kernels read it.
void half_table(const SampleTable& table, std::vector<uint16_t>& out);

// The first and last entries of a half table whose opacity is not zero, as KernelParams'
// shown_first and shown_last; none: first > last.
void shown_entries(const std::vector<uint16_t>& half_table, KernelParams& k);

struct PacketCount {
  int64_t taken = 0;    // samples evaluated
  int64_t skipped = 0;  // samples in empty macrocells, known transparent without a look
};

// Front-to-back compositing of each lane's samples [k0, k1) onto its accumulator, with early
// termination per lane; `use` (SampleUse bits, not kLabels): kShade, Phong shading with a
// headlight; kGradientOpacity, k's gradient opacity. Each combination is its own compiled kernel.
// It runs the AVX-512 kernel where the CPU has it, else the AVX2 one (packets_supported()).
PacketCount march_packet_composite(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                   int use);

// The kernels themselves, each built for its instruction set alone (packet_avx512.cpp,
// packet_avx2.cpp) and called only where the CPU has it.
bool packets_avx512();
bool packets_avx2();
PacketCount march_packet_avx512(const PacketBrick& brick, const KernelParams& k, Packet& p, int use);
PacketCount march_packet_avx2(const PacketBrick& brick, const KernelParams& k, Packet& p, int use);

}  // namespace ra
