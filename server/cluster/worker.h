// A render worker: registers with the coordinator, loads the bricks it is asked to project from
// the dataset files, projects them with OpenMP threads, sends each tile piece straight to the
// worker that composites its region, composites its own region and returns it.
#pragma once

#include <atomic>
#include <string>

#include "worker_core.h"

namespace ra {

// What the core needs (worker_core.h), and the sockets.
struct WorkerOptions : WorkerCoreOptions {
  std::string coordinator = "tcp://127.0.0.1:7001";  // the coordinator's worker port
  int tile_port = 0;      // its tile endpoint's port, on `host`; 0: any free one
  std::string curve_key;  // cluster key file: CURVE; empty: plain TCP
};

// Runs until `stop` is set; returns a process exit status.
int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop);

}  // namespace ra
