// Which packet kernel this CPU runs, decided once.
#include "packet.h"

namespace ra {
namespace {

const bool kAvx512 = packets_avx512();
const bool kAvx2 = packets_avx2();

}  // namespace

bool packets_supported() { return kAvx512 || kAvx2; }

PacketCount march_packet_composite(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                   int use) {
  return kAvx512 ? march_packet_avx512(brick, k, p, use) : march_packet_avx2(brick, k, p, use);
}

}  // namespace ra
