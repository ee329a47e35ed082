// Ray packets: 16 rays marched together through one brick with AVX-512 (thesis chapter 4's
// locality, plus SIMD). The scalar kernel in raycast.h stays the reference; the packet kernel
// takes the same samples at the same t and must give the same picture within 1/255.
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

// True if this CPU runs the AVX-512 packet kernel.
bool packets_supported();

// The sample table in half precision, four values per entry, as the packet kernel reads it.
void half_table(const SampleTable& table, std::vector<uint16_t>& out);

struct PacketCount {
  int64_t taken = 0;    // samples evaluated
  int64_t skipped = 0;  // samples in empty macrocells, known transparent without a look
};

// Front-to-back compositing of each lane's samples [k0, k1) onto its accumulator, with early
// termination per lane; `use` (SampleUse bits, not kLabels): kShade, Phong shading with a
// headlight; kGradientOpacity, k's gradient opacity. Each combination is its own compiled kernel.
PacketCount march_packet_composite(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                   int use);

}  // namespace ra
