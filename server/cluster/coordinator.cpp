// The coordinator's ZeroMQ shell: two ROUTER sockets (clients, workers), a poll loop, and
// CoordinatorCore for everything the messages mean.
#include "coordinator.h"

#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>

#include "codec.h"
#include "coordinator_core.h"
#include "curve.h"
#include "transport.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-coordinator";

// Finished frames encoded on a thread of their own, in order, so the poll loop keeps serving
// heartbeats while a large PNG compresses. Each encoded frame is handed back through done() and
// announced on an inproc socket that the loop polls.
class Encoder {
 public:
  struct Done {
    std::string client, bytes;  // the encoded FrameResult
    Image8 rgb;
  };

  Encoder(zmq::context_t& ctx, const std::string& wake_endpoint)
      : thread_([this, &ctx, wake_endpoint] { run(ctx, wake_endpoint); }) {}
  ~Encoder() {
    {
      std::lock_guard lock(m_);
      stop_ = true;
    }
    cv_.notify_one();
    thread_.join();
  }

  void add(EncodeJob job) {
    {
      std::lock_guard lock(m_);
      jobs_.push_back(std::move(job));
    }
    cv_.notify_one();
  }
  std::deque<Done> done() {
    std::lock_guard lock(m_);
    return std::exchange(done_, {});
  }

 private:
  void run(zmq::context_t& ctx, const std::string& wake_endpoint) {
    zmq::socket_t wake(ctx, zmq::socket_type::push);
    wake.set(zmq::sockopt::linger, 0);
    wake.connect(wake_endpoint);
    for (;;) {
      EncodeJob job;
      {
        std::unique_lock lock(m_);
        cv_.wait(lock, [&] { return stop_ || !jobs_.empty(); });
        if (stop_) return;
        job = std::move(jobs_.front());
        jobs_.pop_front();
      }
      std::string bytes = encode(encode_frame(job));
      {
        std::lock_guard lock(m_);
        done_.push_back({std::move(job.client), std::move(bytes), std::move(job.rgb)});
      }
      (void)wake.send(zmq::str_buffer("!"), zmq::send_flags::dontwait);
    }
  }

  std::mutex m_;
  std::condition_variable cv_;
  std::deque<EncodeJob> jobs_;
  std::deque<Done> done_;
  bool stop_ = false;
  std::thread thread_;  // last: it starts once the rest is built
};

class Coordinator {
 public:
  Coordinator(const CoordinatorOptions& o, const CurveKeys* keys, const std::atomic<bool>& stop)
      : o_(o), stop_(stop), core_(o), clients_(ctx_, zmq::socket_type::router),
        workers_(ctx_, zmq::socket_type::router), encoded_(ctx_, zmq::socket_type::pull) {
    encoded_.bind(kEncodedEndpoint);  // before the encoder connects to it
    encoder_ = std::make_unique<Encoder>(ctx_, kEncodedEndpoint);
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
                                 {workers_.handle(), 0, ZMQ_POLLIN, 0},
                                 {encoded_.handle(), 0, ZMQ_POLLIN, 0}};
      ra::poll(items, 3, std::chrono::milliseconds(o_.heartbeat_ms / 2));
      std::string id;
      zmq::message_t payload;
      if (items[0].revents & ZMQ_POLLIN)
        while (receive_routed(clients_, id, payload)) {
          if (is_dataset_query(view(payload))) {  // answered at once, beside the frames
            auto query = decode_dataset_query(view(payload));
            const uint64_t refused = query.ok() ? 0 : dataset_query_id(view(payload));
            send_routed(clients_, id, encode(core_.on_query(std::move(query), now_ms(), refused)));
            continue;
          }
          auto request = decode_frame_request(view(payload));
          const uint64_t refused = request.ok() ? 0 : frame_request_id(view(payload));
          send(core_.on_request(id, std::move(request), now_ms(), refused));
        }
      if (items[1].revents & ZMQ_POLLIN)
        while (receive_routed(workers_, id, payload))
          send(core_.on_worker(id, decode_worker_message(view(payload)), now_ms()));
      if (items[2].revents & ZMQ_POLLIN) {
        zmq::message_t wake;
        while (encoded_.recv(wake, zmq::recv_flags::dontwait)) {
        }
        for (Encoder::Done& d : encoder_->done()) {
          send_routed(clients_, d.client, std::move(d.bytes));
          core_.on_encoded(std::move(d.rgb));
        }
      }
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
    for (EncodeJob& job : out.to_encode) encoder_->add(std::move(job));
  }

  static constexpr const char* kEncodedEndpoint = "inproc://encoded";

  const CoordinatorOptions& o_;
  const std::atomic<bool>& stop_;
  CoordinatorCore core_;
  zmq::context_t ctx_;
  std::unique_ptr<ZapHandler> zap_;  // before the sockets: destroyed after them
  zmq::socket_t clients_, workers_;
  zmq::socket_t encoded_;             // wakes the loop when the encoder has finished a frame
  std::unique_ptr<Encoder> encoder_;  // after the sockets: stopped before they close
};

}  // namespace

int run_coordinator(const CoordinatorOptions& options, const std::atomic<bool>& stop) {
  return run_process<Coordinator>(kName, options, stop);
}

}  // namespace ra
