// rendasunder-coordinator: options in, run_coordinator out.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "coordinator.h"
#include "signals.h"

int main(int argc, char** argv) {
  ra::CoordinatorOptions o;
  for (int i = 1; i < argc; ++i) {
    std::string f = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "rendasunder-coordinator: error: %s needs a value\n", f.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (f == "--bind") o.bind = value();
    else if (f == "--port") o.port = std::atoi(value().c_str());
    else if (f == "--data") o.data_dir = value();
    else if (f == "--replication") o.replication = std::atof(value().c_str());
    else if (f == "--lb-threshold") o.lb_threshold = std::atof(value().c_str());
    else if (f == "--curve-key") o.curve_key = value();
    else if (f == "--max-frame-samples") o.max_frame_samples = std::atof(value().c_str());
    else if (f == "--brick-edge") o.brick_edge = ra::brick_edge_option(value());
    else {
      std::fprintf(stderr,
                   "rendasunder-coordinator: error: unknown option '%s'\nusage: "
                   "rendasunder-coordinator --data DIR [--port P] [--bind ADDR] "
                   "[--replication R] [--lb-threshold X] [--max-frame-samples S] "
                   "[--brick-edge E] [--curve-key FILE]\n",
                   f.c_str());
      return 2;
    }
  }
  if (!(o.lb_threshold > 0 && o.lb_threshold <= 1)) {
    std::fprintf(stderr, "rendasunder-coordinator: error: --lb-threshold must be in (0, 1]\n");
    return 2;
  }
  if (!(o.max_frame_samples > 0)) {
    std::fprintf(stderr, "rendasunder-coordinator: error: --max-frame-samples must be above 0\n");
    return 2;
  }
  if (o.brick_edge < 0) {
    std::fprintf(stderr,
                 "rendasunder-coordinator: error: --brick-edge must be 8..1024 (0: from the L2)\n");
    return 2;
  }
  if (!(o.replication >= 1)) {
    std::fprintf(stderr, "rendasunder-coordinator: error: --replication must be at least 1\n");
    return 2;
  }
  ra::stop_on_signals();
  return ra::run_coordinator(o, ra::stop_flag());
}
