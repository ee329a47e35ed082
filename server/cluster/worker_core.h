// A render worker's logic without its sockets: it takes events (a message from the coordinator,
// one from a peer, the clock) and returns the messages to send. The ZeroMQ shell in worker.cpp
// decodes what arrives, calls these, and sends what they return; the tests call them directly.
//
// A frame here, from its WorkerPlan to its RegionResult:
//   plan         the dataset (opened at the plan's brick edge) and the transfer function (its
//                body comes with the first plan that needs it) are resolved; bricks the plan
//                moves are sent to the workers that project them, and awaited from those that
//                hold them; evictions and a fresh placement drop what is no longer ours
//   step         once the awaited bricks are here (or kAwaitMs has passed: they are read from
//                the dataset file instead), the projection runs on the worker's projection
//                thread (Projector) with the brick reads it needs, so heartbeats go on; when it
//                ends, every worker gets the pieces in its region in TileBatches of bounded
//                size, the final one marked last
//   peer         pieces for this worker's region are kept; pieces and bricks that come before
//                their plan wait for it (a bounded number of frames)
//   step         once every worker's last batch is here the region is composited and sent
// A plan of the image partition (settings.partition image_tiled: every worker holds every brick)
// has no tiles: the worker traces its region's rays across the bricks that meet it and sends the
// region as soon as that ends.
// A plan that arrives while a projection runs stops it and waits for it to end (it may evict the
// bricks that projection reads); a frame that has not ended after kFrameTimeoutMs fails.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "caches.h"
#include "frame.h"
#include "messages.h"

namespace ra {

struct WorkerCoreOptions {
  std::string data_dir = "data";   // dataset folders with a meta.json each
  std::string host = "127.0.0.1";  // the address peers reach it at, and the coordinator's logs
  int threads = 0;                 // 0: all
  int64_t memory_budget_bytes = 0; // advertised; 0: unlimited
  int heartbeat_ms = 250;
  int liveness = 4;  // intervals of silence before the coordinator counts as gone
  // Tile pieces for one worker go in batches of at most this many bytes (a piece larger than it
  // goes alone), well under kMaxMessageBytes, which a receiver refuses beyond.
  int64_t max_batch_bytes = int64_t(64) << 20;
  // Called on the projection thread once a projection's result is ready: the shell's wake-up
  // (step() then sends the tiles), so no poll interval is added to a frame.
  std::function<void()> projected;
};

// The one thread a worker projects on, a frame at a time, for the worker's life. OpenMP keeps
// its team and the renderer its thread-local buffers from frame to frame, as in one process (a
// thread a frame made both anew), and a job's result is ready before `done` is called: the shell
// woken by it finds the result, instead of a poll interval later.
class Projector {
 public:
  using Job = std::function<Result<FrameStats>()>;
  explicit Projector(std::function<void()> done);
  ~Projector();  // after the job in hand ends
  // At most one job at a time: the last one's future is ready.
  std::future<Result<FrameStats>> run(Job job);

 private:
  void loop();
  std::function<void()> done_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::optional<std::packaged_task<Result<FrameStats>()>> job_;
  bool stop_ = false;
  std::thread thread_;  // last: it starts once the members it reads are made
};

// What one event asks the shell to send, in order.
struct WorkerOutbox {
  std::vector<WorkerMessage> to_coordinator;
  std::vector<std::pair<std::string, PeerMessage>> to_peers;  // (tile endpoint, message)
};

class WorkerCore {
 public:
  // How long bricks from other workers are awaited before they are read from the dataset file:
  // a sender that has the brick sends it at once, one that has not (or died) sends nothing.
  static constexpr double kAwaitMs = 300;
  // Messages may come before their plan for the next kEarlyFrames frames, kEarlyBytes in all.
  static constexpr uint64_t kEarlyFrames = 8;
  static constexpr int64_t kEarlyBytes = int64_t(kMaxMessageBytes);

  // `tile_endpoint`: where this worker's peers reach it.
  WorkerCore(WorkerCoreOptions options, std::string tile_endpoint);
  ~WorkerCore();

  // A new connection to the coordinator: the frame in flight is dropped, a Registration sent.
  WorkerOutbox on_connect(double now);
  // What decode_coordinator_message / decode_peer_message returned.
  WorkerOutbox on_coordinator(Result<CoordinatorMessage> message, double now);
  WorkerOutbox on_peer(Result<PeerMessage> message, double now);
  // The frame's progress; call often while projecting(). Every event's outbox carries a
  // heartbeat when one is due.
  WorkerOutbox step(double now);

  bool coordinator_silent(double now) const {
    return now - heard_ms_ > double(o_.heartbeat_ms) * o_.liveness;
  }
  bool projecting() const { return frame_ && !frame_->projected; }
  int id() const { return id_; }  // the coordinator's number for it, for logs; -1 before a Welcome
  int64_t malformed() const { return malformed_; }

 private:
  struct Frame {
    WorkerPlan plan;
    FramePlan layout;  // regions and ranks, as the compositing step wants them
    RenderSettings settings;
    TransferFunction tf;
    Dataset* dataset = nullptr;
    std::set<int> awaiting;                  // bricks to project that another worker is sending
    std::vector<std::pair<int, int>> loads;  // (level, brick) to read from the dataset's files
    // The projection writes into `tiles` and `traced` and reads `cancel`: a frame that goes
    // (failed, replaced by a new plan, the coordinator gone) tells its projection to stop and
    // waits for it to end before they are freed.
    std::vector<BrickTile> tiles;
    ImageRGBA traced;  // the image partition's region, traced across every brick
    std::atomic<bool> cancel{false};
    std::future<Result<FrameStats>> projection;
    ~Frame() {
      cancel = true;
      if (projection.valid()) projection.wait();
    }
    bool launched = false, projected = false;
    FrameStats stats;
    std::vector<TilePiece> pieces;  // for this worker's region
    std::set<int> lasts;            // workers whose last batch came
    double started_ms = 0, projected_ms = 0, transfer_ms = 0;
    int64_t tile_bytes = 0;
  };

  void start_frame(WorkerPlan plan, double now);
  void end_frame();  // frame_ goes; a projection in flight is waited for
  void prepare_bricks(Frame& f);
  void launch_if_ready(double now);
  void send_tiles(double now);
  void send_region(double now);
  void take(TileBatch& b);  // moves the pieces it keeps
  void receive_brick(BrickTransfer& b);
  void send_brick(const Frame& f, const Transfer& t);
  static int64_t payload_bytes(const PeerMessage& m);
  void drop_oldest_early();
  void fail(const WorkerPlan& plan, const std::string& why,
            ErrorCode code = ErrorCode::internal);
  Dataset* dataset(const std::string& id, int edge, std::string& why);
  WorkerOutbox take_outbox(double now);

  WorkerCoreOptions o_;
  std::string endpoint_;
  std::map<std::string, Dataset> datasets_;
  TransferFunctionCache tfs_;
  std::map<uint64_t, std::vector<PeerMessage>> early_;  // by frame id
  int64_t early_bytes_ = 0;  // their payloads
  uint64_t last_plan_ = 0;   // the newest plan's frame id
  Projector projector_;      // before frame_: a frame's projection ends before the thread
  std::unique_ptr<Frame> frame_;
  std::vector<BrickTile> spare_tiles_;  // the last projection's, whose buffers the next reuses
  ImageRGBA spare_traced_;               // and the last traced region's
  std::optional<WorkerPlan> next_plan_;  // came while a projection ran
  int id_ = -1;
  double heard_ms_ = 0, heartbeat_sent_ms_ = -1e300;
  int64_t malformed_ = 0;
  WorkerOutbox out_;
};

}  // namespace ra
