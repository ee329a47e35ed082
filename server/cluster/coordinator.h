// The coordinator (thesis §6.2's master process): takes frame requests from clients, knows which
// worker holds which brick, plans each frame (footprints, regions, the three-tier assignment),
// sends each worker its plan, assembles the regions they return and encodes the frame.
#pragma once

#include <atomic>
#include <string>

#include "coordinator_core.h"

namespace ra {

// What the core needs (coordinator_core.h), and the sockets.
struct CoordinatorOptions : CoordinatorCoreOptions {
  std::string bind = "127.0.0.1";  // loopback unless told otherwise
  int port = 7000;                 // clients; workers connect to port + 1
  std::string curve_key;           // cluster key file: CURVE on both sockets; empty: plain TCP
};

int run_coordinator(const CoordinatorOptions& options, const std::atomic<bool>& stop);

}  // namespace ra
