// The cluster's one log facility and clock, shared by the processes' cores and shells.
#pragma once

#include <chrono>
#include <cstdio>
#include <string>

namespace ra {

inline double now_ms() {
  return std::chrono::duration<double, std::milli>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// One log line with severity; `frame` and `worker` are printed when known (>= 0).
inline void log(const char* process, const char* severity, long long frame, int worker,
                const std::string& message) {
  char where[64] = "";
  if (frame >= 0 && worker >= 0) std::snprintf(where, sizeof where, " frame=%lld worker=%d", frame, worker);
  else if (frame >= 0) std::snprintf(where, sizeof where, " frame=%lld", frame);
  else if (worker >= 0) std::snprintf(where, sizeof where, " worker=%d", worker);
  std::fprintf(stderr, "%s %s%s: %s\n", process, severity, where, message.c_str());
}

}  // namespace ra
