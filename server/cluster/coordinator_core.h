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
//                kept with its brick costs; the last one assembles the frame, which the shell
//                encodes off its loop (EncodeJob) and sends to the client. A worker that lost a transfer function body makes the
//                frame be planned again with the bodies resent (at most kMaxAttempts times).
//   on_query     a DatasetQuery is answered at once, beside the frames: the dataset asked about
//                (opened as for its frames), or the listing of the data directory
// A frame may go in passes, one a turn: a costly one (frame_samples_bound above slice_samples,
// or more than slice_pixels) in strips of rows, so that between its strips the other sessions'
// frames are served and one large snapshot cannot hold a small one for long; one whose object
// partition's tiles would take more of a worker than its memory budget leaves them
// (tile_budget), found when it is planned, in strips each within it (the plan is dropped and the
// request queued again, first); one asked for with
// `accumulate` N as N jittered frames, averaged. One frame is in passes at a time (it holds its
// image between turns); others wait their turn. A request past its timeout_ms is dropped,
// whether queued, between passes or in flight. An accumulation that `yields` (a live view's) is
// answered early, with the mean of the frames it has, once a newer request of its session is
// queued at the end of one of its frames: the user has moved on.
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <optional>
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
  // Copies of each brick among the workers (§6.2), at most one a worker and what the memory
  // budgets hold. Two let the balancer even out the work without moving bricks: on the MRI with
  // 2 workers, estimated balance 0.85 -> 0.99 and no transfers, where 1 moved 6 bricks a frame.
  double replication = 2;
  double lb_threshold = 0.8;
  int jpeg_quality = 90;
  int heartbeat_ms = 250;
  int liveness = 4;      // intervals without a message before a worker is dead
  int max_pending = 64;  // queued frame requests beyond which clients are told to retry
  int max_pending_per_session = 4;
  // The most samples a frame may take (frame_samples_bound): a 4096x4096 frame of a 1000-voxel
  // diagonal at step 1. Beyond it a request is refused TOO_LARGE before it is planned.
  double max_frame_samples = 1.6e10;
  // A frame above either is rendered in strips within both: about a second of these 2 cores.
  double slice_samples = 1e9;
  int64_t slice_pixels = int64_t(4) << 20;
};

// A finished frame for its client, to be encoded off the message loop: a 4096x4096 PNG takes
// seconds, longer than the workers' liveness.
struct EncodeJob {
  std::string client;
  FrameResult result;  // all but the image
  Image8 rgb;
  int jpeg_quality = 90;
};
// Encodes it: the result with its image and encode_ms, or an error. `rgb` stays.
FrameResult encode_frame(EncodeJob& job);

// What one event asks the shell to do: ZeroMQ routing ids with their messages, in order, and
// frames to encode, each answered with on_encoded() when done.
struct CoordinatorOutbox {
  std::vector<std::pair<std::string, CoordinatorMessage>> to_workers;
  std::vector<std::pair<std::string, FrameResult>> to_clients;
  std::vector<EncodeJob> to_encode;
};

// The figures the statistics report about the coordinator itself.
struct CoordinatorCounters {
  int64_t malformed = 0;  // requests and worker messages refused as malformed or inconsistent
  int64_t replans = 0;    // frames planned again (a lost worker, a lost transfer function)
  int64_t frames = 0;     // frames planned (each pass of a frame in passes is one)
  int64_t expired = 0;    // requests dropped past their timeout
};

class CoordinatorCore {
 public:
  explicit CoordinatorCore(CoordinatorCoreOptions options);
  ~CoordinatorCore();

  // `request` as decode_frame_request returned it: an error is answered INVALID_REQUEST, for
  // `refused_id` (frame_request_id of the bytes).
  CoordinatorOutbox on_request(const std::string& client, Result<FrameRequest> request, double now,
                               uint64_t refused_id = 0);
  // `message` as decode_worker_message returned it from the worker with routing id `worker`.
  CoordinatorOutbox on_worker(const std::string& worker, Result<WorkerMessage> message, double now);
  // Call at least every heartbeat_ms / 2.
  CoordinatorOutbox tick(double now);
  // `query` as decode_dataset_query returned it: an error is answered INVALID_REQUEST, for
  // `refused_id` (dataset_query_id of the bytes). One dataset's answer has its values (it is
  // opened, as for its frames); an unknown one is UNKNOWN_DATASET. A listing is of the data
  // directory's folders with a readable meta.json, scanned at most once every kListingMs and
  // over at most kMaxListingEntries entries (beyond them, or kMaxDatasetsListed datasets, it is
  // truncated).
  DatasetReply on_query(Result<DatasetQuery> query, double now, uint64_t refused_id = 0);
  static constexpr double kListingMs = 1000;
  static constexpr int kMaxListingEntries = 1024;
  // An EncodeJob is done; its image buffer comes back for the next frame.
  void on_encoded(Image8 rgb);

  // Frames encoding at once, beyond which no new frame starts (each holds its image).
  static constexpr int kMaxEncoding = 2;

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
    std::set<TransferFunctionCache::Key> tfs_sent;  // (id, serial)s it has been sent (it caches them)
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
    double deadline_ms = 0;  // on the core's clock; 0: none
    int pass = -1;           // of a frame in passes: the next pass to render (passes_)
    int strips = 1;  // at least this many: its object-partition tiles did not fit in one go
  };
  struct Passes {  // the frame rendered in passes, between their turns
    std::vector<PixelRect> windows;  // each pass's strip
    int strips = 1;                  // passes per jittered frame: k's are [k strips, (k+1) strips)
    std::vector<int> jitter;         // and its jitter
    int accumulate = 1;              // frames averaged
    Image8 rgb;     // one frame: its strips, as they come
    ImageRGBA sum;  // frames averaged: the sum of their finished pixels
    FrameStats stats;
    ClusterStats cluster;
    double started_ms = 0;
  };
  struct InFlight {  // the frame being rendered
    uint64_t frame_id = 0;
    Pending request;
    std::vector<std::string> workers;  // routing ids, index = worker in the plan
    FramePlan plan;
    TransferFunction tf;
    TransferFunctionCache::Key tf_key;  // as the workers know it: (id, serial)
    RenderSettings settings;  // the request's, with the window and jitter of its pass
    std::vector<std::vector<uint16_t>> regions;  // each worker's region, half precision,
    std::vector<std::string> rgb8;               // or finished in 8 bits (WorkerPlan::rgb8)
    std::vector<double> brick_cost;  // the image partition's: the bands' parts of each brick's
    std::vector<double> run_cost;    // and of each run of kBandRows rows of the screen
    std::vector<bool> received;
    ClusterStats cluster;
    FrameStats stats;
    double started_ms = 0;
  };

  struct Listing {  // the data directory's datasets, as a DatasetReply lists them
    std::vector<ServedDataset> datasets;
    bool truncated = false;
    double scanned_ms = 0;
  };
  const Listing& listing(double now);

  void on_registration(const std::string& id, const Registration& r, double now);
  void on_region(const std::string& id, RegionResult r, double now);
  void reap(double now);
  void replan();
  bool start_next(double now);
  bool waits(const Pending& p);
  bool superseded(const Pending& p) const;
  void answer_passes(Pending& p, double t0, double now);
  int strips_for(const BrickedVolume& volume, const RenderSettings& s) const;
  int passes_for(const BrickedVolume& volume, const FrameRequest& r) const;
  void start_frame(Pending p, DatasetState& d, const TransferFunction& tf,
                   TransferFunctionCache::Key tf_key, double now);
  std::vector<std::string> usable_workers(const DatasetState& d);
  int64_t tile_bound(const std::vector<std::string>& workers) const;
  Result<Holdings> placement(const DatasetState& d, const std::vector<std::string>& workers);
  void send_plans(const DatasetState& d, bool placed);
  DatasetState* dataset(const std::string& id, std::string& why);
  void finish(double now);
  bool bands_in_rgb8(const InFlight& f) const;
  void regions_to_rgb8(const InFlight& f, const DatasetState& d, Image8& rgb);
  void add_regions(const InFlight& f, const DatasetState& d, ImageRGBA& sum) const;
  static ImageRGBA finished_region(const InFlight& f, const DatasetState& d, size_t w);
  void answer(const Pending& p, Image8& rgb, FrameStats stats, ClusterStats cluster,
              double started_ms, double t0, double now);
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
  std::unique_ptr<Passes> passes_;
  uint64_t registrations_ = 0;
  double last_beat_ = -1e300;
  Image8 rgb_;  // the 8-bit frame; its buffer comes back from the encoder, for the next frame
  ImageRGBA reduced_;  // a reduced frame's regions, upsampled in place; reused
  int encoding_ = 0;  // EncodeJobs not yet done
  CoordinatorCounters counters_;
  CoordinatorOutbox out_;
  std::optional<Listing> listing_;
};

}  // namespace ra
