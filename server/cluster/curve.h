// CURVE authentication and encryption for the cluster's sockets (ZeroMQ's CurveZMQ, RFC 26).
// Every process of a cluster holds the same keypair, in a file `rendasunder-keygen` writes.
// Servers (the coordinator's two sockets, each worker's tile socket) encrypt, and accept only
// clients that prove they hold the cluster's secret key: a ZAP handler compares each client's
// public key with the cluster's. Without a key file, sockets are plain TCP, as before.
#pragma once

#include <atomic>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "status.h"
#include "transport.h"

namespace ra {

struct CurveKeys {
  std::string public_key, secret_key;  // Z85, 40 characters each
};

Result<CurveKeys> make_curve_keys();
// The file: comment lines, then "public=<Z85>" and "secret=<Z85>".
Status write_curve_keys(const std::string& path, const CurveKeys& keys);  // mode 0600
Result<CurveKeys> load_curve_keys(const std::string& path);

// Runs serve(keys) with the cluster key in `path`, or serve(nullptr) for an empty path (plain
// TCP). A key that cannot be read is logged as `process`'s error and gives exit status 2.
template <class Serve>
int with_curve_keys(const char* process, const std::string& path, Serve serve) {
  if (path.empty()) return serve(nullptr);
  auto keys = load_curve_keys(path);
  if (!keys.ok()) {
    log(process, "error", -1, -1, keys.message());
    return 2;
  }
  return serve(&*keys);
}

// A cluster process's main: its object made with the CURVE keys (if any) and run, a ZeroMQ
// failure logged as one line and exit status 1.
template <class Process, class Options>
int run_process(const char* name, const Options& options, const std::atomic<bool>& stop) {
  return with_curve_keys(name, options.curve_key, [&](const CurveKeys* keys) {
    try {
      Process p(options, keys, stop);
      return p.run();
    } catch (const zmq::error_t& e) {
      log(name, "error", -1, -1, std::string("ZeroMQ: ") + e.what());
      return 1;
    }
  });
}

void curve_server(zmq::socket_t& s, const CurveKeys& keys);
void curve_client(zmq::socket_t& s, const CurveKeys& keys);

// Answers ZAP requests for the server sockets of one context (inproc://zeromq.zap.01): made
// before those sockets bind, stopped when destroyed.
class ZapHandler {
 public:
  ZapHandler(zmq::context_t& ctx, const CurveKeys& keys);
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

 private:
  void run(zmq::socket_t socket);

  std::string public_key_;  // 32 bytes, decoded
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace ra
