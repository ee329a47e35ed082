// A render worker: registers with the coordinator, loads the bricks it is asked to project from
// the dataset files, projects them with OpenMP threads, sends each tile piece straight to the
// worker that composites its region, composites its own region and returns it.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

namespace ra {

struct WorkerOptions {
  std::string coordinator = "tcp://127.0.0.1:7001";  // the coordinator's worker port
  std::string data_dir = "data";                     // dataset folders with a meta.json each
  std::string host = "127.0.0.1";                    // the address peers reach this worker at
  int tile_port = 0;                                 // its tile endpoint's port; 0: any free one
  int threads = 0;                                   // 0: all
  int64_t memory_budget_bytes = 0;                   // advertised; 0: unlimited
  std::string curve_key;                             // cluster key file: CURVE; empty: plain TCP
  int heartbeat_ms = 250;
  int liveness = 4;  // intervals of silence before the coordinator counts as gone
};

// Runs until `stop` is set; returns a process exit status.
int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop);

}  // namespace ra
