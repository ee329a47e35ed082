// The coordinator's ZeroMQ shell: two ROUTER sockets (clients, workers), a poll loop, and
// CoordinatorCore for everything the messages mean.
#include "coordinator.h"

#include <memory>

#include "codec.h"
#include "coordinator_core.h"
#include "curve.h"
#include "transport.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-coordinator";

class Coordinator {
 public:
  Coordinator(const CoordinatorOptions& o, const CurveKeys* keys, const std::atomic<bool>& stop)
      : o_(o), stop_(stop), core_(o), clients_(ctx_, zmq::socket_type::router),
        workers_(ctx_, zmq::socket_type::router) {
    if (keys) {
      zap_ = std::make_unique<ZapHandler>(ctx_, *keys);
      curve_server(clients_, *keys);
      curve_server(workers_, *keys);
    }
    clients_.set(zmq::sockopt::linger, 0);
    workers_.set(zmq::sockopt::linger, 0);
    // libzmq refuses larger frames before allocating them: a peer announcing a huge frame is
    // disconnected, not obeyed.
    clients_.set(zmq::sockopt::maxmsgsize, int64_t(kMaxFrameRequestBytes));
    workers_.set(zmq::sockopt::maxmsgsize, int64_t(kMaxMessageBytes));
    clients_.bind("tcp://" + o.bind + ":" + std::to_string(o.port));
    workers_.bind("tcp://" + o.bind + ":" + std::to_string(o.port + 1));
    log(kName, "info", -1, -1,
        "clients at tcp://" + o.bind + ":" + std::to_string(o.port) + ", workers at port " +
            std::to_string(o.port + 1));
  }

  int run() {
    while (!stop_) {
      zmq::pollitem_t items[] = {{clients_.handle(), 0, ZMQ_POLLIN, 0},
                                 {workers_.handle(), 0, ZMQ_POLLIN, 0}};
      ra::poll(items, 2, std::chrono::milliseconds(o_.heartbeat_ms / 2));
      std::string id;
      zmq::message_t payload;
      if (items[0].revents & ZMQ_POLLIN)
        while (receive_routed(clients_, id, payload))
          send(core_.on_request(id, decode_frame_request(view(payload)), now_ms()));
      if (items[1].revents & ZMQ_POLLIN)
        while (receive_routed(workers_, id, payload))
          send(core_.on_worker(id, decode_worker_message(view(payload)), now_ms()));
      send(core_.tick(now_ms()));
    }
    const CoordinatorCounters& c = core_.counters();
    log(kName, "info", -1, -1,
        std::to_string(c.frames) + " frames planned, " + std::to_string(c.replans) +
            " planned again, " + std::to_string(c.malformed) + " malformed messages refused");
    return 0;
  }

 private:
  void send(CoordinatorOutbox out) {
    for (auto& [id, m] : out.to_workers) send_routed(workers_, id, encode(m));
    for (auto& [id, r] : out.to_clients) send_routed(clients_, id, encode(r));
  }

  const CoordinatorOptions& o_;
  const std::atomic<bool>& stop_;
  CoordinatorCore core_;
  zmq::context_t ctx_;
  std::unique_ptr<ZapHandler> zap_;  // before the sockets: destroyed after them
  zmq::socket_t clients_, workers_;
};

}  // namespace

int run_coordinator(const CoordinatorOptions& options, const std::atomic<bool>& stop) {
  return run_process<Coordinator>(kName, options, stop);
}

}  // namespace ra
