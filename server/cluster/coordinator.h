// The coordinator (thesis §6.2's master process): takes frame requests from clients, knows which
// worker holds which brick, plans each frame (footprints, regions, the three-tier assignment),
// sends each worker its plan, assembles the regions they return and encodes the frame.
#pragma once

#include <atomic>
#include <string>

namespace ra {

struct CoordinatorOptions {
  std::string bind = "127.0.0.1";  // loopback unless told otherwise
  int port = 7000;                 // clients; workers connect to port + 1
  std::string data_dir = "data";
  double replication = 1;
  double lb_threshold = 0.8;
  int jpeg_quality = 90;
  int heartbeat_ms = 250;
  int liveness = 4;        // intervals without a message before a worker is dead
  int max_pending = 64;    // queued frame requests beyond which clients are told to retry
  int max_pending_per_session = 4;
  std::string curve_key;   // cluster key file: CURVE on both sockets; empty: plain TCP
};

int run_coordinator(const CoordinatorOptions& options, const std::atomic<bool>& stop);

}  // namespace ra
