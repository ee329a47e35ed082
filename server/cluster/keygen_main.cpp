// rendasunder-keygen FILE: a new cluster key (CurveZMQ keypair) for --curve-key.
#include <cstdio>
#include <string>

#include "curve.h"

int main(int argc, char** argv) {
  if (argc != 2 || std::string(argv[1]).rfind("-", 0) == 0) {
    std::fprintf(stderr, "usage: rendasunder-keygen FILE\n"
                         "writes a new cluster key; give it to the coordinator, the workers and the "
                         "gateway (--curve-key FILE, RENDASUNDER_CURVE_KEY=FILE)\n");
    return 2;
  }
  auto keys = ra::make_curve_keys();
  if (!keys.ok()) {
    std::fprintf(stderr, "rendasunder-keygen: error: %s\n", keys.message().c_str());
    return 1;
  }
  if (ra::Status s = ra::write_curve_keys(argv[1], *keys); !s.ok()) {
    std::fprintf(stderr, "rendasunder-keygen: error: %s\n", s.message().c_str());
    return 1;
  }
  std::printf("wrote the cluster key to %s (public key %s)\n", argv[1], keys->public_key.c_str());
  return 0;
}
