// rendasunder-worker: options in, run_worker out.
#include <malloc.h>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "signals.h"
#include "worker.h"

int main(int argc, char** argv) {
  ra::WorkerOptions o;
  for (int i = 1; i < argc; ++i) {
    std::string f = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "rendasunder-worker: error: %s needs a value\n", f.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (f == "--coordinator") o.coordinator = value();
    else if (f == "--data") o.data_dir = value();
    else if (f == "--host") o.host = value();
    else if (f == "--threads") o.threads = std::atoi(value().c_str());
    else if (f == "--memory-budget") o.memory_budget_bytes = std::atoll(value().c_str());
    else if (f == "--tile-port") o.tile_port = std::atoi(value().c_str());
    else if (f == "--curve-key") o.curve_key = value();
    else {
      std::fprintf(stderr,
                   "rendasunder-worker: error: unknown option '%s'\nusage: rendasunder-worker "
                   "--coordinator tcp://HOST:PORT --data DIR [--host ADDR] [--tile-port P] [--threads N] [--curve-key FILE] "
                   "[--memory-budget BYTES]\n",
                   f.c_str());
      return 2;
    }
  }
  // Bricks in transit and tile batches are buffers of a megabyte or so, made and freed every frame.
  // A fixed mmap threshold gives each its own pages, returned when it is freed; glibc's sliding
  // threshold would put them on the heap after the first free, where they fragment and stay.
  mallopt(M_MMAP_THRESHOLD, 256 << 10);
  ra::stop_on_signals();
  return ra::run_worker(o, ra::stop_flag());
}
