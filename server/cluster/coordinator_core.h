// The coordinator's logic without its sockets (thesis §6.2's master process): it takes events
// (a client's request, a worker's message, the clock) and returns the messages to send. The
// ZeroMQ shell in coordinator.cpp decodes what arrives, calls these, and sends what they return;
// the tests call them directly.
//
// Its state machine, one frame at a time:
//   on_request   queue the request (per-session and total bounds, else OVERLOADED)
//   tick         heartbeats; workers silent for `liveness` intervals are removed, and a frame
//                that had them is planned again; a frame older than kFrameTimeoutMs fails; with
//                no frame in flight the next request starts: sessions take turns (fair queue),
//                the dataset and transfer function are resolved, the caches are placed afresh
//                when the set of workers changed, the frame is planned (plan_frame) and each
//                worker gets its WorkerPlan
//   on_worker    a Registration gets a Welcome; a RegionResult is checked against the plan and
//                kept with its brick costs; the last one assembles and encodes the frame and
//                answers the client. A worker that lost a transfer function body makes the
//                frame be planned again with the bodies resent (at most kMaxAttempts times).
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "caches.h"
#include "frame.h"
#include "messages.h"

namespace ra {

struct CoordinatorCoreOptions {
  std::string data_dir = "data";
  int brick_edge = 0;  // 0: auto_brick_edge, from this machine's L2
  double replication = 1;
  double lb_threshold = 0.8;
  int jpeg_quality = 90;
  int heartbeat_ms = 250;
  int liveness = 4;      // intervals without a message before a worker is dead
  int max_pending = 64;  // queued frame requests beyond which clients are told to retry
  int max_pending_per_session = 4;
  // The most samples a frame may take (frame_samples_bound): a 4096x4096 frame of a 1000-voxel
  // diagonal at step 1. Beyond it a request is refused TOO_LARGE before it is planned.
  double max_frame_samples = 1.6e10;
};

// What one event asks the shell to send: ZeroMQ routing ids with their messages, in order.
struct CoordinatorOutbox {
  std::vector<std::pair<std::string, CoordinatorMessage>> to_workers;
  std::vector<std::pair<std::string, FrameResult>> to_clients;
};

// The figures the statistics report about the coordinator itself.
struct CoordinatorCounters {
  int64_t malformed = 0;  // requests and worker messages refused as malformed or inconsistent
  int64_t replans = 0;    // frames planned again (a lost worker, a lost transfer function)
  int64_t frames = 0;     // frames planned
};

class CoordinatorCore {
 public:
  explicit CoordinatorCore(CoordinatorCoreOptions options);
  ~CoordinatorCore();

  // `request` as decode_frame_request returned it: an error is answered INVALID_REQUEST.
  CoordinatorOutbox on_request(const std::string& client, Result<FrameRequest> request, double now);
  // `message` as decode_worker_message returned it from the worker with routing id `worker`.
  CoordinatorOutbox on_worker(const std::string& worker, Result<WorkerMessage> message, double now);
  // Call at least every heartbeat_ms / 2.
  CoordinatorOutbox tick(double now);

  int workers() const { return int(links_.size()); }
  const CoordinatorCounters& counters() const { return counters_; }

  // Plans of one request: after a worker lost its transfer function, or workers left mid-frame.
  static constexpr int kMaxAttempts = 3;

 private:
  struct WorkerLink {
    std::string tile_endpoint;
    int threads = 1;
    int64_t memory_budget = 0;  // bytes for brick cache slots; 0: unlimited
    double heard_ms = 0;
    std::set<TransferFunctionCache::Key> tfs_sent;  // bodies it has been sent (it caches them)
    bool told_too_small = false;  // its budget holds no brick: logged once
  };
  struct DatasetState {
    Dataset data;  // geometry and value ranges; no voxels resident here
    Holdings holdings;
    std::vector<std::string> placed_on;  // the worker routing ids `holdings` refers to
    BrickHistory history;
  };
  struct Pending {
    std::string client;
    std::string session;  // the unit of fairness: the client's socket and its session id
    FrameRequest request;
    int attempts = 0;     // times it was planned again
  };
  struct InFlight {  // the frame being rendered
    uint64_t frame_id = 0;
    Pending request;
    std::vector<std::string> workers;  // routing ids, index = worker in the plan
    FramePlan plan;
    TransferFunction tf;
    std::vector<std::vector<uint16_t>> regions;  // each worker's region, half precision
    std::vector<bool> received;
    ClusterStats cluster;
    FrameStats stats;
    double started_ms = 0;
  };

  void on_registration(const std::string& id, const Registration& r, double now);
  void on_region(const std::string& id, RegionResult r, double now);
  void reap(double now);
  void replan();
  void start_next(double now);
  void start_frame(Pending p, DatasetState& d, const TransferFunction& tf, double now);
  std::vector<std::string> usable_workers(const DatasetState& d);
  Result<Holdings> placement(const DatasetState& d, const std::vector<std::string>& workers);
  void send_plans(const DatasetState& d, bool placed);
  DatasetState* dataset(const std::string& id, std::string& why);
  void finish(double now);
  void fail_frame(ErrorCode code, const std::string& why);
  void reply_error(const std::string& client, uint64_t request_id, ErrorCode code,
                   const std::string& message);
  CoordinatorOutbox take();

  CoordinatorCoreOptions o_;
  std::map<std::string, WorkerLink> links_;  // by routing id; plans index workers in this order
  std::map<std::string, DatasetState> datasets_;
  TransferFunctionCache tfs_;
  std::deque<Pending> queue_;
  std::map<std::string, uint64_t> served_;  // session -> turn it was last served
  uint64_t turns_ = 0;
  std::unique_ptr<InFlight> frame_;
  uint64_t registrations_ = 0;
  double last_beat_ = -1e300;
  Image8 rgb_;  // the 8-bit frame, reused
  CoordinatorCounters counters_;
  CoordinatorOutbox out_;
};

}  // namespace ra
