// SIGINT and SIGTERM set a flag the process loops watch, so they stop cleanly.
#pragma once

#include <atomic>
#include <csignal>

namespace ra {

inline std::atomic<bool>& stop_flag() {
  static std::atomic<bool> stop{false};
  return stop;
}

inline void stop_on_signals() {
  struct sigaction sa {};
  sa.sa_handler = [](int) { stop_flag() = true; };
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

}  // namespace ra
