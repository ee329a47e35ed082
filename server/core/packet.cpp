// Which packet kernel this CPU runs, decided once.
#include "packet.h"

#include <algorithm>

namespace ra {
namespace {

const bool kAvx512 = packets_avx512();
const bool kAvx2 = packets_avx2();

}  // namespace

bool packets_supported() { return kAvx512 || kAvx2; }

void shown_entries(const std::vector<uint16_t>& half_table, KernelParams& k) {
  const int entries = int(half_table.size() / 4);  // (r, g, b, a), and padding of whole entries
  k.shown_first = entries, k.shown_last = -1;
  for (int i = 0; i < entries; ++i)
    if ((half_table[4 * size_t(i) + 3] & 0x7FFF) != 0) {  // +0 and -0 are transparent
      k.shown_first = std::min(k.shown_first, i);
      k.shown_last = i;
    }
}

PacketCount march_packet_composite(const PacketBrick& brick, const KernelParams& k, Packet& p,
                                   int use) {
  return kAvx512 ? march_packet_avx512(brick, k, p, use) : march_packet_avx2(brick, k, p, use);
}

}  // namespace ra
