// The ZeroMQ side of the cluster's processes: the few helpers every shell uses. Messages are
// encoded and decoded by codec.h; nothing here throws past the call but connect and bind.
#pragma once

#include <cerrno>
#include <chrono>
#include <string>
#include <string_view>
#include <zmq.hpp>

#include "log.h"

namespace ra {

// Bytes from codec.h's encode() as a ZeroMQ message, without copying them again.
inline zmq::message_t message(std::string bytes) {
  auto* owned = new std::string(std::move(bytes));
  return zmq::message_t(
      owned->data(), owned->size(),
      [](void*, void* hint) { delete static_cast<std::string*>(hint); }, owned);
}

inline std::string_view view(const zmq::message_t& m) {
  return {static_cast<const char*>(m.data()), m.size()};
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

// Reads one [routing id][payload] message from a ROUTER socket without waiting. A message of
// another shape leaves `payload` empty (it then decodes as an error); false: nothing to read.
inline bool receive_routed(zmq::socket_t& s, std::string& identity, zmq::message_t& payload) {
  zmq::message_t id;
  if (!s.recv(id, zmq::recv_flags::dontwait)) return false;
  identity = id.to_string();
  if (!id.more() || !s.recv(payload, zmq::recv_flags::dontwait)) {
    payload.rebuild(size_t(0));
    return true;
  }
  if (payload.more()) {  // extra frames: drop them and the message
    zmq::message_t extra;
    while (s.recv(extra, zmq::recv_flags::dontwait) && extra.more()) {
    }
    payload.rebuild(size_t(0));
  }
  return true;
}

inline void send_routed(zmq::socket_t& s, const std::string& identity, std::string bytes) {
  (void)s.send(zmq::buffer(identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait);
  (void)s.send(message(std::move(bytes)), zmq::send_flags::dontwait);
}

}  // namespace ra
