#include "worker_core.h"

#include <chrono>
#include <thread>

#include "log.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-worker";

bool ready(const std::future<Result<FrameStats>>& f) {
  return f.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

// A plan of the image partition: the worker traces its region across every brick.
bool by_image(const WorkerPlan& plan) { return plan.settings.partition != Partition::object_blocked; }

}  // namespace

Projector::Projector(std::function<void()> done)
    : done_(std::move(done)), thread_([this] { loop(); }) {}

Projector::~Projector() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  wake_.notify_one();
  thread_.join();
}

std::future<Result<FrameStats>> Projector::run(Job job) {
  std::packaged_task<Result<FrameStats>()> task(std::move(job));
  auto result = task.get_future();
  {
    std::lock_guard lock(mutex_);
    RA_CHECK(!job_);
    job_ = std::move(task);
  }
  wake_.notify_one();
  return result;
}

void Projector::loop() {
  for (;;) {
    std::packaged_task<Result<FrameStats>()> task;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [&] { return stop_ || job_; });
      if (!job_) return;  // stopped with nothing left to do
      task = std::move(*job_);
      job_.reset();
    }
    task();  // the future is ready ...
    if (done_) done_();  // ... before the shell is woken
  }
}

WorkerCore::WorkerCore(WorkerCoreOptions options, std::string tile_endpoint)
    : o_(std::move(options)), endpoint_(std::move(tile_endpoint)), projector_(o_.projected) {}
WorkerCore::~WorkerCore() = default;

WorkerOutbox WorkerCore::take_outbox(double now) {
  // Any message counts as a heartbeat; one is added when nothing went for an interval.
  if (out_.to_coordinator.empty() && now - heartbeat_sent_ms_ >= o_.heartbeat_ms)
    out_.to_coordinator.push_back(Heartbeat{});
  if (!out_.to_coordinator.empty()) heartbeat_sent_ms_ = now;
  return std::exchange(out_, {});
}

WorkerOutbox WorkerCore::on_connect(double now) {
  end_frame();
  next_plan_.reset();
  last_plan_ = 0;  // a new coordinator numbers its frames from 1
  heard_ms_ = now;
  Registration r;
  r.threads = o_.threads > 0 ? o_.threads : int(std::thread::hardware_concurrency());
  r.memory_budget_bytes = o_.memory_budget_bytes;
  r.tile_endpoint = endpoint_;
  r.host = o_.host;
  out_.to_coordinator.push_back(std::move(r));
  return take_outbox(now);
}

WorkerOutbox WorkerCore::on_coordinator(Result<CoordinatorMessage> message, double now) {
  heard_ms_ = now;  // any message counts as a heartbeat
  if (!message.ok()) {
    ++malformed_;
    log(kName, "warning", -1, id_, "dropped a message from the coordinator: " + message.message());
  } else if (const auto* w = std::get_if<Welcome>(&*message)) {
    id_ = w->worker;
    log(kName, "info", -1, id_, "registered, tiles at " + endpoint_);
  } else if (auto* plan = std::get_if<WorkerPlan>(&*message)) {
    if (projecting() && frame_->launched) {  // see step()
      frame_->cancel = true;  // the coordinator has moved on
      next_plan_ = std::move(*plan);
    } else {
      start_frame(std::move(*plan), now);
    }
  }
  return take_outbox(now);
}

WorkerOutbox WorkerCore::on_peer(Result<PeerMessage> message, double now) {
  if (!message.ok()) {
    ++malformed_;
    log(kName, "warning", -1, id_, "dropped a message from a peer: " + message.message());
    return take_outbox(now);
  }
  const uint64_t frame = std::visit([](const auto& m) { return m.frame_id; }, *message);
  if (frame_ && frame == frame_->plan.frame_id) {
    if (auto* b = std::get_if<TileBatch>(&*message)) take(*b);
    else receive_brick(std::get<BrickTransfer>(*message));
  } else if (frame > last_plan_ && (frame <= last_plan_ + kEarlyFrames || frame <= kEarlyFrames)) {
    // Pieces that came before their plan, for one of the next few frames (or the first few of a
    // restarted coordinator): at most kEarlyBytes of them, the oldest frames dropped first.
    early_bytes_ += payload_bytes(*message);
    early_[frame].push_back(std::move(*message));
    while (early_bytes_ > kEarlyBytes || early_.size() > kEarlyFrames) drop_oldest_early();
  }  // else: from an abandoned frame, or from far off: no plan will come for it
  return take_outbox(now);
}

WorkerOutbox WorkerCore::step(double now) {
  if (next_plan_) {
    // A re-plan replaces the frame in flight once its projection has ended: that projection
    // reads bricks the new plan may evict.
    if (frame_ && frame_->launched && !frame_->projected && !ready(frame_->projection))
      return take_outbox(now);
    end_frame();
    WorkerPlan plan = std::move(*next_plan_);
    next_plan_.reset();
    start_frame(std::move(plan), now);
  }
  if (frame_) launch_if_ready(now);
  if (frame_ && frame_->launched && !frame_->projected && ready(frame_->projection))
    send_tiles(now);
  if (frame_ && frame_->projected && int(frame_->lasts.size()) == int(frame_->plan.regions.size()))
    send_region(now);
  else if (frame_ && now - frame_->started_ms > kFrameTimeoutMs)
    fail(frame_->plan, "gave up waiting for tile pieces from the other workers");
  return take_outbox(now);
}

Dataset* WorkerCore::dataset(const std::string& id, int edge, std::string& why) {
  auto it = datasets_.find(id);
  if (it != datasets_.end() && it->second.volume->edge() == edge) return &it->second;
  if (it != datasets_.end()) datasets_.erase(it);
  auto d = open_dataset(o_.data_dir, id, edge, /*keep_all=*/o_.memory_budget_bytes == 0);
  if (!d.ok()) {
    why = d.message();
    return nullptr;
  }
  return &datasets_.emplace(id, std::move(*d)).first->second;
}

int64_t WorkerCore::payload_bytes(const PeerMessage& m) {
  if (const auto* t = std::get_if<BrickTransfer>(&m)) return int64_t(t->voxels.size());
  int64_t bytes = 0;
  for (const TilePiece& p : std::get<TileBatch>(m).pieces) bytes += int64_t(p.rgba.size() * 2);
  return bytes;
}

void WorkerCore::drop_oldest_early() {
  for (const PeerMessage& m : early_.begin()->second) early_bytes_ -= payload_bytes(m);
  early_.erase(early_.begin());
}

void WorkerCore::end_frame() {
  if (frame_ && frame_->projected) {
    spare_tiles_ = std::move(frame_->tiles);
    spare_traced_ = std::move(frame_->traced);
  }
  frame_.reset();  // waits for a projection in flight
}

void WorkerCore::start_frame(WorkerPlan plan, double now) {
  end_frame();
  last_plan_ = plan.frame_id;
  const TransferFunctionCache::Key key{plan.transfer_function.id, plan.transfer_function.version};
  if (plan.transfer_function.body) tfs_.put(key, *plan.transfer_function.body);
  const TransferFunctionCache::Entry* tf = tfs_.find(key);
  if (!tf) {
    fail(plan, "transfer function '" + key.first + "' version " + std::to_string(key.second) +
                   " was never sent", ErrorCode::unknown_transfer_function);
    return;
  }
  std::string why;
  Dataset* d = dataset(plan.dataset, plan.brick_edge, why);
  if (!d) {
    log(kName, "error", (long long)plan.frame_id, id_, why);
    fail(plan, "cannot serve dataset '" + plan.dataset + "'");
    return;
  }
  const int bricks = int(d->volume->bricks().size());
  for (const auto* list : {&plan.front_to_back, &plan.projects, &plan.evictions, &plan.holdings})
    for (int b : *list)
      if (b >= bricks) {
        fail(plan, "the plan names brick " + std::to_string(b) + " of " + std::to_string(bricks));
        return;
      }
  auto f = std::make_unique<Frame>();
  f->tiles = std::move(spare_tiles_);
  f->traced = std::move(spare_traced_);
  f->started_ms = now;
  f->tf = tf->body;
  f->settings = plan.settings;
  f->settings.threads = o_.threads;
  if (by_image(plan)) f->settings.window = plan.regions[plan.worker];
  f->layout.regions = plan.regions;
  f->layout.rank.assign(size_t(bricks), -1);
  for (size_t i = 0; i < plan.front_to_back.size(); ++i) f->layout.rank[plan.front_to_back[i]] = int(i);
  f->dataset = d;
  f->plan = std::move(plan);
  // Transfers first (§6.2): send what others will project, await what this worker will.
  for (const Transfer& t : f->plan.transfers) {
    if (t.brick >= bricks) continue;
    if (t.from == f->plan.worker) send_brick(*f, t);
    else if (t.to == f->plan.worker) f->awaiting.insert(t.brick);
  }
  prepare_bricks(*f);
  frame_ = std::move(f);
  // Pieces and bricks that came before the plan.
  const uint64_t id = frame_->plan.frame_id;
  if (auto early = early_.find(id); early != early_.end())
    for (PeerMessage& m : early->second) {
      if (auto* b = std::get_if<TileBatch>(&m)) take(*b);
      else receive_brick(std::get<BrickTransfer>(m));
    }
  while (!early_.empty() && early_.begin()->first <= id) drop_oldest_early();
  launch_if_ready(now);
}

// Bricks nobody sends come from the dataset file: the first time a worker holds them. A brick
// sampled from a coarser level (multiresolution) is read from that level in the brick store,
// which every worker reads; coarse bricks this worker does not project this frame are dropped
// (the planner leaves a coarse brick with its reader while it can). The reading is done with
// the projection, off the shell's thread, which keeps answering heartbeats.
void WorkerCore::prepare_bricks(Frame& f) {
  BrickedVolume& volume = *f.dataset->volume;
  const std::vector<uint8_t> levels = f.dataset->renderer->levels(f.plan.camera, f.tf, f.settings);
  std::vector<uint8_t> mine(volume.bricks().size(), 0);  // the bricks this frame projects
  for (int b : f.plan.projects) mine[b] = 1;
  for (int k = 1; k < volume.levels(); ++k) {
    BrickedVolume& level = volume.level(k);
    for (const Brick& b : level.bricks())
      if (level.resident(b.id) && (levels[b.id] != k || !mine[b.id])) level.evict(b.id);
  }
  for (int b : f.plan.projects)
    if ((levels[b] > 0 || !f.awaiting.count(b)) && !volume.level(levels[b]).resident(b))
      f.loads.push_back({levels[b], b});
  // Evictions after the sends, never a brick this frame projects.
  for (int b : f.plan.evictions)
    if (!mine[b]) volume.evict(b);
  if (!f.plan.holdings.empty()) {  // the caches start afresh: keep only what is ours now
    std::vector<uint8_t> keep(volume.bricks().size(), 0);
    for (int b : f.plan.holdings) keep[b] = 1;
    for (const Brick& b : volume.bricks())
      if (!keep[b.id] && !mine[b.id] && !f.awaiting.count(b.id)) volume.evict(b.id);
  }
}

void WorkerCore::send_brick(const Frame& f, const Transfer& t) {
  const BrickedVolume& v = *f.dataset->volume;
  BrickTransfer m{f.plan.frame_id, f.plan.dataset, t.brick, f.plan.worker, {}};
  // A brick this worker holds but has never read goes without its voxels: the receiver reads it
  // from the dataset file itself, as fast as this worker would, at once, and this thread stays
  // free.
  if (v.resident(t.brick)) {
    const Brick& brick = v.bricks()[t.brick];
    m.voxels.assign(reinterpret_cast<const char*>(v.voxels<uint8_t>(brick)), v.brick_bytes(brick));
  }
  out_.to_peers.emplace_back(f.plan.tile_endpoints[t.to], std::move(m));
}

void WorkerCore::receive_brick(BrickTransfer& b) {
  Frame& f = *frame_;
  if (!f.awaiting.count(b.brick) || b.dataset != f.plan.dataset) return;
  if (b.voxels.empty()) {  // the sender has not read it either
    f.loads.push_back({0, b.brick});
    f.awaiting.erase(b.brick);
    return;
  }
  Status st = f.dataset->volume->install(b.brick, reinterpret_cast<const uint8_t*>(b.voxels.data()),
                                         b.voxels.size());
  if (!st.ok()) {
    ++malformed_;
    log(kName, "warning", (long long)f.plan.frame_id, id_, st.message());
    return;  // it is loaded from the file when the wait runs out
  }
  f.awaiting.erase(b.brick);
}

void WorkerCore::take(TileBatch& b) {
  Frame& f = *frame_;
  const PixelRect& region = f.layout.regions[f.plan.worker];
  for (TilePiece& piece : b.pieces) {
    if (piece.brick >= int(f.layout.rank.size()) || !contains(region, piece.rect)) {
      ++malformed_;
      continue;
    }
    f.pieces.push_back(std::move(piece));
  }
  if (b.last && b.from_worker >= 0 && b.from_worker < int(f.plan.regions.size()))
    f.lasts.insert(b.from_worker);
}

// Projection starts once every awaited brick is here; a sender that does not deliver within
// kAwaitMs is replaced by the dataset file.
void WorkerCore::launch_if_ready(double now) {
  Frame& f = *frame_;
  if (f.launched) return;
  if (!f.awaiting.empty() && now - f.started_ms < kAwaitMs) return;
  if (!f.awaiting.empty())
    log(kName, "warning", (long long)f.plan.frame_id, id_,
        std::to_string(f.awaiting.size()) + " bricks did not arrive (brick " +
            std::to_string(*f.awaiting.begin()) + ", ...); loading them from the dataset file");
  for (int b : f.awaiting) f.loads.push_back({0, b});  // read with the projection, below
  f.awaiting.clear();
  f.transfer_ms = now - f.started_ms;
  Renderer* r = f.dataset->renderer.get();
  BrickedVolume* v = f.dataset->volume.get();
  auto projection = [r, v, camera = f.plan.camera, tf = f.tf, s = f.settings,
                     loads = std::move(f.loads), projects = f.plan.projects, tiles = &f.tiles,
                     traced = &f.traced, image = by_image(f.plan),
                     cancel = &f.cancel]() -> Result<FrameStats> {
    for (auto [level, b] : loads)
      if (Status st = v->level(level).load(b); !st.ok()) return st;
    if (!image) return r->project(camera, tf, s, projects, *tiles, cancel);
    if (s.window.empty()) return FrameStats{};  // a band of no rows (an image lower than the cluster)
    return r->render_window(camera, tf, s, *traced, cancel);
  };
  f.projection = projector_.run(std::move(projection));
  f.launched = true;
}

// Every other worker gets its pieces from us in batches of at most max_batch_bytes, the final
// one (which may be empty) with the `last` mark.
void WorkerCore::send_tiles(double now) {
  Frame& f = *frame_;
  auto stats = f.projection.get();
  if (!stats.ok()) {
    fail(f.plan, stats.message());
    return;
  }
  f.projected = true;
  f.projected_ms = now;
  f.stats = *stats;
  const int n = int(f.plan.regions.size());
  if (by_image(f.plan)) {  // nothing to exchange: the region is done
    for (int w = 0; w < n; ++w) f.lasts.insert(w);
    return;
  }
  const TileBatch empty{f.plan.frame_id, f.plan.worker, {}, false};
  std::vector<TileBatch> batches(static_cast<size_t>(n), empty);
  std::vector<int64_t> bytes(static_cast<size_t>(n), 0);
  std::vector<PixelRect> others = f.layout.regions;
  others[size_t(f.plan.worker)] = {};  // its own region is composited from the tiles as they are
  for (const BrickTile& t : f.tiles) {
    std::vector<TilePiece> pieces = split_tile(t, others, f.settings.mode);
    for (int w = 0; w < n; ++w) {
      const int64_t size = int64_t(pieces[w].rgba.size() * 2);
      if (size == 0) continue;
      f.tile_bytes += size;
      if (bytes[w] > 0 && bytes[w] + size > o_.max_batch_bytes) {
        out_.to_peers.emplace_back(f.plan.tile_endpoints[w], std::exchange(batches[w], empty));
        bytes[w] = 0;
      }
      bytes[w] += size;
      batches[w].pieces.push_back(std::move(pieces[w]));
    }
  }
  for (int w = 0; w < n; ++w) {
    batches[w].last = true;
    if (w == f.plan.worker) f.lasts.insert(w);
    else out_.to_peers.emplace_back(f.plan.tile_endpoints[w], std::move(batches[w]));
  }
}

void WorkerCore::send_region(double now) {
  Frame& f = *frame_;
  const double t0 = now_ms();
  RegionResult r;
  r.frame_id = f.plan.frame_id;
  r.worker = f.plan.worker;
  r.rect = f.layout.regions[f.plan.worker];
  if (by_image(f.plan)) {
    f.traced.reshape(r.rect.width(), r.rect.height());  // a band of no rows traced nothing
    // Finished: colours, whatever the mode.
    if (f.plan.rgb8) r.rgb8 = band_rgb8(f.traced, f.settings.threads);
    else r.rgba = encode_region(f.traced, Mode::composite);
    // The time of each run of kBandRows rows it holds, for the next frame's cuts: its tiles'
    // time, scaled to all the band took (the rays made before, the tables, the threads), so
    // that bands compare by what they cost whole.
    const std::vector<double>& rows = f.stats.row_cost_ns;
    double tiles = 0;
    for (int y = r.rect.y0; y < r.rect.y0 + int(rows.size()); ++y) {
      const size_t run = size_t(y / kBandRows - r.rect.y0 / kBandRows);
      if (run >= r.run_cost_ns.size()) r.run_cost_ns.resize(run + 1, 0);
      r.run_cost_ns[run] += rows[size_t(y - r.rect.y0)];
      tiles += rows[size_t(y - r.rect.y0)];
    }
    const double whole = (f.projected_ms - f.started_ms - f.transfer_ms) * 1e6 * f.stats.threads;
    if (tiles > 0 && whole > tiles)
      for (double& ns : r.run_cost_ns) ns *= whole / tiles;
    // Each brick's part in this band; the coordinator adds the bands' parts.
    for (int b : f.plan.projects)
      if (b < int(f.stats.brick_cost_ns.size())) {
        r.bricks.push_back(b);
        r.brick_cost_ns.push_back(f.stats.brick_cost_ns[b]);
      }
  } else {
    r.rgba = encode_region(composite_region(f.tiles, f.pieces, f.layout, f.plan.worker,
                                            f.settings.mode, f.settings.threads),
                           f.settings.mode);
    for (const BrickTile& t : f.tiles) {
      r.bricks.push_back(t.brick);
      r.brick_cost_ns.push_back(t.cost_ns);
    }
  }
  r.stats = f.stats;
  r.worker_stats.worker = f.plan.worker;
  r.worker_stats.project_ms = f.projected_ms - f.started_ms - f.transfer_ms;
  r.worker_stats.transfer_ms = f.transfer_ms;
  r.worker_stats.exchange_ms = now - f.projected_ms;
  r.worker_stats.composite_ms = now_ms() - t0;
  r.worker_stats.tile_bytes = f.tile_bytes;
  r.worker_stats.bricks = by_image(f.plan) ? int(f.plan.projects.size()) : int(f.tiles.size());
  out_.to_coordinator.push_back(std::move(r));
  end_frame();
}

void WorkerCore::fail(const WorkerPlan& plan, const std::string& why, ErrorCode code) {
  log(kName, "error", (long long)plan.frame_id, id_, why);
  RegionResult r;
  r.frame_id = plan.frame_id;
  r.worker = plan.worker;
  r.error = Error{code, why};
  out_.to_coordinator.push_back(std::move(r));
  end_frame();
}

}  // namespace ra
