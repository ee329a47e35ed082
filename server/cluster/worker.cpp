// The worker's ZeroMQ shell: a DEALER to the coordinator, a PULL socket for tile pieces and
// bricks from its peers, a PUSH socket to each peer, a poll loop, and WorkerCore for everything
// the messages mean.
#include "worker.h"

#include <fcntl.h>
#include <unistd.h>

#include <map>
#include <memory>

#include "codec.h"
#include "curve.h"
#include "transport.h"
#include "worker_core.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-worker";

class Worker {
 public:
  Worker(const WorkerOptions& o, const CurveKeys* keys, const std::atomic<bool>& stop)
      : o_(o), stop_(stop), keys_(keys), peers_in_(ctx_, zmq::socket_type::pull) {
    if (keys_) {
      zap_ = std::make_unique<ZapHandler>(ctx_, *keys_);
      curve_server(peers_in_, *keys_);
    }
    peers_in_.set(zmq::sockopt::rcvhwm, 0);
    peers_in_.set(zmq::sockopt::maxmsgsize, int64_t(kMaxMessageBytes));  // no huge allocations
    peers_in_.bind("tcp://" + o.host + ":" + (o.tile_port > 0 ? std::to_string(o.tile_port) : "*"));
    if (pipe2(wake_, O_NONBLOCK | O_CLOEXEC) != 0) throw zmq::error_t();
    WorkerCoreOptions core = o;
    core.projected = [fd = wake_[1]] {
      const char byte = 1;
      (void)!write(fd, &byte, 1);
    };
    core_ = std::make_unique<WorkerCore>(core, peers_in_.get(zmq::sockopt::last_endpoint));
  }
  ~Worker() {
    core_.reset();  // its projection ends before the pipe closes
    close(wake_[0]);
    close(wake_[1]);
  }

  int run() {
    connect();
    while (!stop_) {
      // The projection's end wakes the loop through the pipe, its result ready; the short
      // interval while a frame is in hand keeps step()'s deadlines (bricks awaited, the frame's).
      zmq::pollitem_t items[] = {{coordinator_->handle(), 0, ZMQ_POLLIN, 0},
                                 {peers_in_.handle(), 0, ZMQ_POLLIN, 0},
                                 {nullptr, wake_[0], ZMQ_POLLIN, 0}};
      ra::poll(items, 3, std::chrono::milliseconds(core_->projecting() ? 2 : o_.heartbeat_ms / 2));
      if (items[2].revents & ZMQ_POLLIN) {
        char drain[64];
        while (read(wake_[0], drain, sizeof drain) > 0) {
        }
      }
      zmq::message_t m;
      if (items[0].revents & ZMQ_POLLIN)
        while (coordinator_->recv(m, zmq::recv_flags::dontwait))
          send(core_->on_coordinator(decode_coordinator_message(view(m)), now_ms()));
      if (items[1].revents & ZMQ_POLLIN)
        while (peers_in_.recv(m, zmq::recv_flags::dontwait))
          send(core_->on_peer(decode_peer_message(view(m)), now_ms()));
      // Judged on what has just been read: time this thread spends working below is not the
      // coordinator's silence.
      const bool silent = core_->coordinator_silent(now_ms());
      send(core_->step(now_ms()));
      if (silent) {
        log(kName, "warning", -1, core_->id(), "coordinator silent; reconnecting");
        connect();
      }
    }
    log(kName, "info", -1, core_->id(),
        std::to_string(core_->malformed()) + " malformed messages refused");
    return 0;
  }

 private:
  void connect() {
    coordinator_ = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::dealer);
    if (keys_) curve_client(*coordinator_, *keys_);
    coordinator_->set(zmq::sockopt::linger, 0);
    coordinator_->set(zmq::sockopt::maxmsgsize, int64_t(kMaxMessageBytes));
    coordinator_->connect(o_.coordinator);
    send(core_->on_connect(now_ms()));
  }

  void send(WorkerOutbox out) {
    for (WorkerMessage& m : out.to_coordinator)  // moved: a region's pixels are not copied
      (void)coordinator_->send(message(encode(std::move(m))), zmq::send_flags::dontwait);
    for (const auto& [endpoint, m] : out.to_peers)
      if (zmq::socket_t* s = peer(endpoint))
        (void)s->send(message(encode(m)), zmq::send_flags::dontwait);
  }

  // The socket to a peer's tile endpoint; null (logged) if it cannot be connected: one bad
  // endpoint costs its messages, not the worker.
  zmq::socket_t* peer(const std::string& endpoint) {
    auto it = peers_.find(endpoint);
    if (it == peers_.end()) {
      auto s = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::push);
      if (keys_) curve_client(*s, *keys_);
      s->set(zmq::sockopt::linger, 0);
      s->set(zmq::sockopt::sndhwm, 0);
      try {
        s->connect(endpoint);
      } catch (const zmq::error_t& e) {
        log(kName, "error", -1, core_->id(), "cannot reach a peer at " + endpoint + ": " + e.what());
        return nullptr;
      }
      it = peers_.emplace(endpoint, std::move(s)).first;
    }
    return it->second.get();
  }

  const WorkerOptions& o_;
  const std::atomic<bool>& stop_;
  const CurveKeys* keys_;  // null: plain TCP
  zmq::context_t ctx_;
  std::unique_ptr<ZapHandler> zap_;  // before the sockets: destroyed after them
  std::unique_ptr<zmq::socket_t> coordinator_;
  zmq::socket_t peers_in_;
  std::map<std::string, std::unique_ptr<zmq::socket_t>> peers_;
  int wake_[2] = {-1, -1};  // a pipe: the projection's thread writes a byte when it ends
  std::unique_ptr<WorkerCore> core_;  // last: its projection ends before the sockets close
};

}  // namespace

int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop) {
  return run_process<Worker>(kName, options, stop);
}

}  // namespace ra
