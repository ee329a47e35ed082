#include "worker.h"

#include <chrono>
#include <cstring>
#include <future>
#include <map>
#include <set>
#include <memory>
#include <thread>

#include "codec.h"
#include "curve.h"
#include "frame.h"
#include "rendasunder/v1/render.pb.h"
#include "transport.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-worker";

struct Dataset {
  std::unique_ptr<BrickedVolume> volume;
  std::unique_ptr<Renderer> renderer;
};

// One frame's work here: the projection running on its own thread (so heartbeats go on), then
// the pieces of this worker's region as they arrive from every worker.
struct Frame {
  uint64_t id = 0;
  pb::FramePlan plan;
  FramePlan layout;  // regions and ranks, as the compositing step wants them
  RenderSettings settings;
  TransferFunction tf;
  Dataset* dataset = nullptr;
  std::vector<int> projects;
  std::set<int> awaiting;  // bricks to project that another worker is sending
  std::vector<std::pair<int, int>> loads;  // (level, brick) to read from the dataset's files
  bool launched = false;   // the projection is running
  std::future<Result<FrameStats>> projection;
  std::vector<BrickTile> tiles;
  std::vector<TilePiece> pieces;
  int lasts = 0;  // workers that sent their last batch
  bool projected = false;
  double started_ms = 0, projected_ms = 0, transfer_ms = 0;
  int64_t tile_bytes = 0, brick_bytes = 0;
};

// How long bricks from other workers are awaited before they are read from the dataset file:
// a sender that has the brick sends it at once, one that has not (or died) sends nothing.
constexpr double kAwaitMs = 300;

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
    endpoint_ = peers_in_.get(zmq::sockopt::last_endpoint);
  }

  int run() {
    connect();
    while (!stop_) {
      zmq::pollitem_t items[] = {{coordinator_->handle(), 0, ZMQ_POLLIN, 0},
                                 {peers_in_.handle(), 0, ZMQ_POLLIN, 0}};
      ra::poll(items, 2, std::chrono::milliseconds(frame_ && !frame_->projected ? 2 : o_.heartbeat_ms / 2));
      if (items[0].revents & ZMQ_POLLIN) on_coordinator();
      if (items[1].revents & ZMQ_POLLIN) on_peer();
      // Judged on what has just been read: time this thread spends working below is not the
      // coordinator's silence.
      const bool silent = now_ms() - heard_ms_ > double(o_.heartbeat_ms) * o_.liveness;
      if (frame_) step_frame();
      keep_alive();
      if (silent) {
        log(kName, "warning", -1, id_, "coordinator silent; reconnecting");
        connect();
      }
    }
    return 0;
  }

 private:
  // A heartbeat when one is due: from the loop, and from inside work that reads many bricks
  // from the dataset files, so the coordinator never takes a busy worker for a dead one.
  void keep_alive() {
    double t = now_ms();
    if (t - heartbeat_sent_ms_ < o_.heartbeat_ms) return;
    pb::WorkerMessage m;
    m.mutable_heartbeat();
    send_coordinator(m);
    heartbeat_sent_ms_ = t;
  }

  void connect() {
    coordinator_ = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::dealer);
    if (keys_) curve_client(*coordinator_, *keys_);
    coordinator_->set(zmq::sockopt::linger, 0);
    coordinator_->set(zmq::sockopt::maxmsgsize, int64_t(kMaxMessageBytes));
    coordinator_->connect(o_.coordinator);
    pb::WorkerMessage m;
    auto* r = m.mutable_registration();
    r->set_threads(o_.threads > 0 ? o_.threads : int(std::thread::hardware_concurrency()));
    r->set_memory_budget_bytes(o_.memory_budget_bytes);
    r->set_tile_endpoint(endpoint_);
    r->set_host(o_.host);
    send_coordinator(m);
    heard_ms_ = now_ms();
    frame_.reset();
  }

  void send_coordinator(const pb::WorkerMessage& m) {
    (void)coordinator_->send(pack(m), zmq::send_flags::dontwait);
  }

  void on_coordinator() {
    zmq::message_t msg;
    while (coordinator_->recv(msg, zmq::recv_flags::dontwait)) {
      heard_ms_ = now_ms();  // any message counts as a heartbeat
      pb::CoordinatorMessage m;
      if (!parse(msg, m)) {
        ++malformed_;
        log(kName, "warning", -1, id_, "dropped a malformed message from the coordinator");
        continue;
      }
      if (m.has_welcome()) {
        id_ = m.welcome().worker();
        log(kName, "info", -1, id_, "registered, tiles at " + endpoint_);
      } else if (m.has_frame_plan()) {
        start_frame(m.frame_plan());
      }
    }
  }

  void on_peer() {
    zmq::message_t msg;
    while (peers_in_.recv(msg, zmq::recv_flags::dontwait)) {
      pb::PeerMessage m;
      if (!parse(msg, m) || !(m.has_tile_batch() || m.has_brick_transfer())) {
        ++malformed_;
        log(kName, "warning", -1, id_, "dropped a malformed message from a peer");
        continue;
      }
      uint64_t frame = m.has_tile_batch() ? m.tile_batch().frame_id() : m.brick_transfer().frame_id();
      if (frame_ && frame == frame_->id) {
        if (m.has_tile_batch()) take(m.tile_batch());
        else receive_brick(m.brick_transfer());
      } else if (!frame_ || frame > frame_->id) {
        // Pieces that came before their plan; a bounded number of frames, the oldest dropped.
        early_[frame].push_back(std::move(m));
        while (early_.size() > 8) early_.erase(early_.begin());
      }  // else: from an abandoned frame
    }
  }

  void take(const pb::TileBatch& b) {
    for (const pb::TilePiece& p : b.pieces()) {
      TilePiece piece;
      piece.brick = p.brick();
      piece.rect = from_proto(p.rect());
      piece.rgba.resize(p.rgba().size() / 2);
      std::memcpy(piece.rgba.data(), p.rgba().data(), piece.rgba.size() * 2);
      size_t pixels = size_t(std::max(0, piece.rect.width())) * std::max(0, piece.rect.height());
      if (piece.brick < 0 || piece.brick >= int(frame_->layout.rank.size()) ||
          piece.rgba.size() != pixels * 4) {
        ++malformed_;
        continue;
      }
      frame_->pieces.push_back(std::move(piece));
    }
    if (b.last()) ++frame_->lasts;
  }

  Dataset* dataset(const std::string& id, int edge) {
    auto it = datasets_.find(id);
    if (it != datasets_.end() && it->second.volume->edge() == edge) return &it->second;
    if (it != datasets_.end()) datasets_.erase(it);
    auto meta = read_meta(o_.data_dir + "/" + id + "/meta.json");
    if (!meta.ok()) {
      log(kName, "error", -1, id_, meta.message());
      return nullptr;
    }
    auto v = BrickedVolume::open(*meta, edge);
    if (!v.ok()) {
      log(kName, "error", -1, id_, v.message());
      return nullptr;
    }
    Dataset d;
    d.volume = std::move(*v);
    d.renderer = std::make_unique<Renderer>(*d.volume);
    return &datasets_.emplace(id, std::move(d)).first->second;
  }

  void start_frame(const pb::FramePlan& plan) {
    // A new plan replaces the frame in flight (a re-plan): that frame's projection ends first,
    // since it reads bricks this plan may evict. Heartbeats go on meanwhile.
    if (frame_ && frame_->launched && !frame_->projected)
      while (frame_->projection.wait_for(std::chrono::milliseconds(50)) != std::future_status::ready)
        keep_alive();
    frame_.reset();
    auto f = std::make_unique<Frame>();
    f->id = plan.frame_id();
    f->plan = plan;
    f->started_ms = now_ms();
    auto settings = from_proto(plan.settings());
    // The coordinator sends a transfer function's body the first time this worker needs it.
    const auto& ref = plan.transfer_function();
    const std::pair<std::string, uint64_t> key{ref.id(), ref.version()};
    if (ref.has_body()) {
      if (tfs_.size() >= 256) tfs_.clear();
      tfs_[key] = from_proto(ref.body());
    }
    auto tf = tfs_.find(key);
    if (tf == tfs_.end()) {
      fail(plan, "transfer function '" + key.first + "' version " + std::to_string(key.second) +
                     " was never sent", pb::ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION);
      return;
    }
    Dataset* d = dataset(plan.dataset(), plan.brick_edge());
    if (!settings.ok() || !d) {
      fail(plan, settings.ok() ? "cannot serve dataset '" + plan.dataset() + "'" : settings.message());
      return;
    }
    f->tf = tf->second;
    f->settings = *settings;
    f->settings.threads = o_.threads;
    for (const auto& r : plan.regions()) f->layout.regions.push_back(from_proto(r));
    f->layout.rank.assign(d->volume->bricks().size(), -1);
    for (int i = 0; i < plan.front_to_back_size(); ++i) {
      int b = plan.front_to_back(i);
      if (b >= 0 && b < int(f->layout.rank.size())) f->layout.rank[b] = i;
    }
    f->dataset = d;
    f->projects.assign(plan.projects().begin(), plan.projects().end());
    // Transfers first (§6.2): send what others will project, await what this worker will.
    for (const pb::Transfer& t : plan.transfers()) {
      keep_alive();
      if (t.from_worker() == plan.worker()) send_brick(*f, t);
      else if (t.to_worker() == plan.worker()) f->awaiting.insert(t.brick());
    }
    // Bricks nobody sends come from the dataset file: the first time a worker holds them. A
    // brick sampled from a coarser level (multiresolution) is read from that level in the brick
    // store, which every worker reads; coarse bricks this worker does not project this frame
    // are dropped (the planner leaves a coarse brick with its reader while it can). The reading
    // is done with the projection, off this thread, which keeps answering heartbeats.
    const std::vector<uint8_t> levels = d->renderer->levels(from_proto(plan.camera()), f->settings);
    std::vector<uint8_t> mine(d->volume->bricks().size(), 0);  // the bricks this frame projects
    for (int b : f->projects)
      if (b >= 0 && b < int(mine.size())) mine[b] = 1;
    for (int k = 1; k < d->volume->levels(); ++k) {
      BrickedVolume& level = d->volume->level(k);
      for (const Brick& b : level.bricks())
        if (level.resident(b.id) && (levels[b.id] != k || !mine[b.id])) level.evict(b.id);
    }
    for (int b : f->projects)
      if (b >= 0 && b < int(levels.size()) && (levels[b] > 0 || !f->awaiting.count(b)) &&
          !d->volume->level(levels[b]).resident(b))
        f->loads.push_back({levels[b], b});
    // Evictions after the sends, never a brick this frame projects.
    for (int b : plan.evictions())
      if (b >= 0 && b < int(mine.size()) && !mine[b]) d->volume->evict(b);
    if (plan.holdings_size() > 0) {  // the caches start afresh: keep only what is ours now
      std::vector<uint8_t> keep(d->volume->bricks().size(), 0);
      for (int b : plan.holdings())
        if (b >= 0 && b < int(keep.size())) keep[b] = 1;
      for (const Brick& b : d->volume->bricks())
        if (!keep[b.id] && !mine[b.id] && !f->awaiting.count(b.id)) d->volume->evict(b.id);
    }
    frame_ = std::move(f);
    // Pieces and bricks that came before the plan.
    auto early = early_.find(frame_->id);
    if (early != early_.end())
      for (const auto& m : early->second) {
        if (m.has_tile_batch()) take(m.tile_batch());
        else receive_brick(m.brick_transfer());
      }
    early_.erase(early_.begin(), early_.upper_bound(frame_->id));
    launch_if_ready();
  }

  void send_brick(Frame& f, const pb::Transfer& t) {
    BrickedVolume& v = *f.dataset->volume;
    if (t.brick() < 0 || t.brick() >= int(v.bricks().size()) || t.to_worker() < 0 ||
        t.to_worker() >= f.plan.tile_endpoints_size())
      return;
    // A brick this worker holds but has never read stays unsent: the receiver reads it from the
    // dataset file itself, as fast as this worker would, and this thread stays free.
    if (!v.resident(t.brick())) return;
    pb::PeerMessage m;
    auto* b = m.mutable_brick_transfer();
    b->set_frame_id(f.id);
    b->set_dataset(f.plan.dataset());
    b->set_brick(t.brick());
    b->set_from_worker(f.plan.worker());
    const Brick& brick = v.bricks()[t.brick()];
    b->set_voxels(v.voxels<uint8_t>(brick), v.brick_bytes(brick));
    zmq::message_t msg = pack(m);
    f.brick_bytes += int64_t(msg.size());
    (void)peer(f.plan.tile_endpoints(t.to_worker())).send(std::move(msg), zmq::send_flags::dontwait);
  }

  void receive_brick(const pb::BrickTransfer& b) {
    Frame& f = *frame_;
    if (!f.awaiting.count(b.brick()) || b.dataset() != f.plan.dataset()) return;
    Status st = f.dataset->volume->install(b.brick(),
                                           reinterpret_cast<const uint8_t*>(b.voxels().data()),
                                           b.voxels().size());
    if (!st.ok()) {
      ++malformed_;
      log(kName, "warning", (long long)f.id, id_, st.message());
      return;  // it is loaded from the file when the wait runs out
    }
    f.awaiting.erase(b.brick());
  }

  // Projection starts once every awaited brick is here; a sender that does not deliver within
  // kAwaitMs is replaced by the dataset file.
  void launch_if_ready() {
    Frame& f = *frame_;
    if (f.launched) return;
    if (!f.awaiting.empty() && now_ms() - f.started_ms < kAwaitMs) return;
    if (!f.awaiting.empty())
      log(kName, "warning", (long long)f.id, id_,
          std::to_string(f.awaiting.size()) + " bricks did not arrive (brick " +
              std::to_string(*f.awaiting.begin()) + ", ...); loading them from the dataset file");
    for (int b : f.awaiting) f.loads.push_back({0, b});  // read with the projection, below
    f.awaiting.clear();
    f.transfer_ms = now_ms() - f.started_ms;
    Camera camera = from_proto(f.plan.camera());
    TransferFunction tf = f.tf;
    Renderer* r = f.dataset->renderer.get();
    BrickedVolume* v = f.dataset->volume.get();
    f.projection = std::async(std::launch::async, [r, v, camera, tf, s = f.settings,
                                                   loads = std::move(f.loads),
                                                   projects = f.projects, tiles = &f.tiles]() {
      for (auto [level, b] : loads)
        if (Status st = v->level(level).load(b); !st.ok()) return Result<FrameStats>(st);
      return r->project(camera, tf, s, projects, *tiles);
    });
    f.launched = true;
  }

  void fail(const pb::FramePlan& plan, const std::string& why,
            pb::ErrorCode code = pb::ERROR_CODE_INTERNAL) {
    log(kName, "error", (long long)plan.frame_id(), id_, why);
    pb::WorkerMessage m;
    auto* r = m.mutable_region_image();
    r->set_frame_id(plan.frame_id());
    r->set_worker(plan.worker());
    r->mutable_error()->set_code(code);
    r->mutable_error()->set_message(why);
    send_coordinator(m);
    frame_.reset();
  }

  zmq::socket_t& peer(const std::string& endpoint) {
    auto it = peers_.find(endpoint);
    if (it == peers_.end()) {
      auto s = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::push);
      if (keys_) curve_client(*s, *keys_);
      s->set(zmq::sockopt::linger, 0);
      s->set(zmq::sockopt::sndhwm, 0);
      s->connect(endpoint);
      it = peers_.emplace(endpoint, std::move(s)).first;
    }
    return *it->second;
  }

  void step_frame() {
    launch_if_ready();
    if (!frame_) return;
    Frame& f = *frame_;
    if (f.launched && !f.projected &&
        f.projection.wait_for(std::chrono::seconds(0)) == std::future_status::ready) {
      auto stats = f.projection.get();
      if (!stats.ok()) {
        fail(f.plan, stats.message());
        return;
      }
      f.projected = true;
      f.projected_ms = now_ms();
      project_stats_ = *stats;
      // Every worker gets one batch from us, its pieces and the `last` mark (none may be empty).
      const int n = f.plan.regions_size();
      std::vector<pb::PeerMessage> batches(n);
      for (int w = 0; w < n; ++w) {
        auto* b = batches[w].mutable_tile_batch();
        b->set_frame_id(f.id);
        b->set_from_worker(f.plan.worker());
        b->set_last(true);
      }
      for (const BrickTile& t : f.tiles) {
        std::vector<TilePiece> pieces = split_tile(t, f.layout.regions, f.settings.mode);
        for (int w = 0; w < n; ++w) {
          if (pieces[w].rgba.empty()) continue;
          auto* p = batches[w].mutable_tile_batch()->add_pieces();
          p->set_brick(pieces[w].brick);
          to_proto(pieces[w].rect, p->mutable_rect());
          p->set_rgba(pieces[w].rgba.data(), pieces[w].rgba.size() * 2);
        }
      }
      for (int w = 0; w < n; ++w) {
        zmq::message_t m = pack(batches[w]);
        if (w != f.plan.worker()) f.tile_bytes += int64_t(m.size());
        (void)peer(f.plan.tile_endpoints(w)).send(std::move(m), zmq::send_flags::dontwait);
      }
    }
    if (f.projected && f.lasts == f.plan.regions_size()) {
      double t0 = now_ms();
      ImageRGBA region = composite_region(f.pieces, f.layout, f.plan.worker(), f.settings.mode,
                                          f.settings.threads);
      double composite_ms = now_ms() - t0;
      pb::WorkerMessage m;
      auto* r = m.mutable_region_image();
      r->set_frame_id(f.id);
      r->set_worker(f.plan.worker());
      to_proto(f.layout.regions[f.plan.worker()], r->mutable_rect());
      std::vector<uint16_t> halves = encode_region(region, f.settings.mode);
      r->set_rgba(halves.data(), halves.size() * 2);
      for (const BrickTile& t : f.tiles) {
        r->add_bricks(t.brick);
        r->add_brick_cost_ns(t.cost_ns);
      }
      to_proto(project_stats_, r->mutable_stats());
      WorkerStats ws;
      ws.worker = f.plan.worker();
      ws.project_ms = f.projected_ms - f.started_ms - f.transfer_ms;
      ws.transfer_ms = f.transfer_ms;
      ws.composite_ms = composite_ms;
      ws.tile_bytes = f.tile_bytes;
      ws.bricks = int(f.tiles.size());
      to_proto(ws, r->mutable_worker_stats());
      send_coordinator(m);
      frame_.reset();
    } else if (now_ms() - f.started_ms > 30000) {
      fail(f.plan, "gave up waiting for tile pieces from the other workers");
    }
  }

  const WorkerOptions& o_;
  const std::atomic<bool>& stop_;
  const CurveKeys* keys_;  // null: plain TCP
  zmq::context_t ctx_;
  std::unique_ptr<ZapHandler> zap_;  // before the sockets: destroyed after them
  std::unique_ptr<zmq::socket_t> coordinator_;
  zmq::socket_t peers_in_;
  std::string endpoint_;
  std::map<std::string, std::unique_ptr<zmq::socket_t>> peers_;
  std::map<std::string, Dataset> datasets_;
  std::map<std::pair<std::string, uint64_t>, TransferFunction> tfs_;
  std::map<uint64_t, std::vector<pb::PeerMessage>> early_;
  std::unique_ptr<Frame> frame_;
  FrameStats project_stats_;
  int id_ = -1;
  double heard_ms_ = 0;
  double heartbeat_sent_ms_ = 0;
  int64_t malformed_ = 0;
};

}  // namespace

int run_worker(const WorkerOptions& options, const std::atomic<bool>& stop) {
  return run_process<Worker>(kName, options, stop);
}

}  // namespace ra
