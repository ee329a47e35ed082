// Protobuf messages over ZeroMQ: the few helpers every process uses. Malformed or oversized
// messages are counted and dropped by the caller; nothing here throws past the call.
#pragma once

#include <google/protobuf/message.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <string>
#include <zmq.hpp>

namespace ra {

constexpr size_t kMaxMessageBytes = size_t(256) << 20;  // a 4K frame of half-float tiles fits

inline bool parse(const zmq::message_t& m, google::protobuf::Message& out) {
  return m.size() <= kMaxMessageBytes && out.ParseFromArray(m.data(), int(m.size()));
}

inline zmq::message_t pack(const google::protobuf::Message& m) {
  zmq::message_t out(m.ByteSizeLong());
  m.SerializeToArray(out.data(), int(out.size()));
  return out;
}

// zmq::poll that treats a signal (EINTR) as a timeout: the caller's loop then sees its stop flag.
inline int poll(zmq::pollitem_t* items, size_t n, std::chrono::milliseconds timeout) {
  try {
    return zmq::poll(items, n, timeout);
  } catch (const zmq::error_t& e) {
    if (e.num() == EINTR) return 0;
    throw;
  }
}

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
