#include "coordinator.h"

#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <numeric>
#include <set>
#include <utility>

#include "codec.h"
#include "curve.h"
#include "frame.h"
#include "rendasunder/v1/render.pb.h"
#include "transport.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-coordinator";

// Transfer functions are cached by (id, version): a client sends a body once per version.
using TfKey = std::pair<std::string, uint64_t>;
constexpr size_t kMaxTransferFunctions = 1024;

struct WorkerLink {
  std::string identity;  // ZeroMQ routing id
  std::string tile_endpoint;
  int threads = 1;
  int64_t memory_budget = 0;  // bytes for brick cache slots; 0: unlimited
  double heard_ms = 0;
  std::set<TfKey> tfs_sent;  // bodies it has been sent (it caches them)
};

struct Dataset {
  std::unique_ptr<BrickedVolume> volume;  // geometry and value ranges; no voxels resident
  std::unique_ptr<Renderer> renderer;     // footprints and the finishing step
  Holdings holdings;
  std::vector<std::string> placed_on;     // the worker identities `holdings` refers to
  BrickHistory history;
};

struct Pending {
  std::string client;
  std::string session;  // the unit of fairness: the client's socket and its session id
  FrameRequest request;
  double arrived_ms = 0;
  int attempts = 0;  // times it was planned again
};

// The frame being rendered.
struct InFlight {
  uint64_t frame_id = 0;
  Pending request;
  std::vector<std::string> workers;  // identities, index = worker in the plan
  FramePlan plan;
  TransferFunction tf;
  std::vector<std::vector<uint16_t>> regions;  // each worker's region, half precision
  std::vector<bool> received;
  ClusterStats cluster;
  FrameStats stats;
  double started_ms = 0, planned_ms = 0;
};

class Coordinator {
 public:
  Coordinator(const CoordinatorOptions& o, const CurveKeys* keys, const std::atomic<bool>& stop)
      : o_(o), stop_(stop), clients_(ctx_, zmq::socket_type::router),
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
    double last_beat = 0;
    while (!stop_) {
      zmq::pollitem_t items[] = {{clients_.handle(), 0, ZMQ_POLLIN, 0},
                                 {workers_.handle(), 0, ZMQ_POLLIN, 0}};
      ra::poll(items, 2, std::chrono::milliseconds(o_.heartbeat_ms / 2));
      if (items[0].revents & ZMQ_POLLIN) on_clients();
      if (items[1].revents & ZMQ_POLLIN) on_workers();
      double t = now_ms();
      if (t - last_beat >= o_.heartbeat_ms) {
        pb::CoordinatorMessage beat;
        beat.mutable_heartbeat();
        for (const auto& [id, w] : links_) send_worker(id, beat);
        last_beat = t;
        reap(t);
      }
      if (frame_ && t - frame_->started_ms > 30000) finish_with_error(pb::ERROR_CODE_INTERNAL, "frame timed out");
      if (!frame_ && !queue_.empty()) start_next();
    }
    return 0;
  }

 private:
  void send_worker(const std::string& identity, const pb::CoordinatorMessage& m) {
    (void)workers_.send(zmq::buffer(identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait);
    (void)workers_.send(pack(m), zmq::send_flags::dontwait);
  }

  void reply(const std::string& client, const pb::FrameResult& r) {
    (void)clients_.send(zmq::buffer(client), zmq::send_flags::sndmore | zmq::send_flags::dontwait);
    (void)clients_.send(pack(r), zmq::send_flags::dontwait);
  }

  void reply_error(const std::string& client, uint64_t request_id, pb::ErrorCode code,
                   const std::string& message) {
    pb::FrameResult r;
    r.set_request_id(request_id);
    r.mutable_error()->set_code(code);
    r.mutable_error()->set_message(message);
    reply(client, r);
  }

  // Reads [identity][payload]; anything else is counted and dropped.
  bool receive(zmq::socket_t& s, std::string& identity, zmq::message_t& payload) {
    zmq::message_t id;
    if (!s.recv(id, zmq::recv_flags::dontwait)) return false;
    identity = id.to_string();
    if (!id.more() || !s.recv(payload, zmq::recv_flags::dontwait)) {
      ++malformed_;
      payload.rebuild(size_t(0));
      return true;
    }
    while (payload.more()) {  // extra frames: drop them and the message
      zmq::message_t extra;
      (void)s.recv(extra, zmq::recv_flags::dontwait);
      ++malformed_;
      if (!extra.more()) break;
    }
    return true;
  }

  void on_clients() {
    std::string client;
    zmq::message_t payload;
    while (receive(clients_, client, payload)) {
      auto request = decode_frame_request(std::string_view(payload.data<char>(), payload.size()));
      if (!request.ok()) {
        ++malformed_;
        reply_error(client, 0, pb::ERROR_CODE_INVALID_REQUEST, request.message());
        continue;
      }
      const std::string session = client + "/" + request->session;
      int of_session = int(std::count_if(queue_.begin(), queue_.end(),
                                         [&](const Pending& p) { return p.session == session; }));
      if (int(queue_.size()) >= o_.max_pending || of_session >= o_.max_pending_per_session) {
        reply_error(client, request->request_id, pb::ERROR_CODE_OVERLOADED,
                    "too many frames pending; retry later");
        continue;
      }
      queue_.push_back({client, session, std::move(*request), now_ms()});
    }
  }

  void on_workers() {
    std::string id;
    zmq::message_t payload;
    while (receive(workers_, id, payload)) {
      pb::WorkerMessage m;
      if (!parse(payload, m)) {
        ++malformed_;
        log(kName, "warning", -1, -1, "dropped a malformed message from a worker");
        continue;
      }
      if (m.has_registration()) {
        WorkerLink& w = links_[id];
        w.identity = id;
        w.tfs_sent.clear();
        w.tile_endpoint = m.registration().tile_endpoint();
        w.threads = m.registration().threads();
        w.memory_budget = std::max<int64_t>(0, m.registration().memory_budget_bytes());
        w.heard_ms = now_ms();
        pb::CoordinatorMessage welcome;
        welcome.mutable_welcome()->set_worker(int(links_.size()) - 1);
        welcome.mutable_welcome()->set_heartbeat_interval_ms(o_.heartbeat_ms);
        welcome.mutable_welcome()->set_heartbeat_liveness(o_.liveness);
        send_worker(id, welcome);
        log(kName, "info", -1, -1, "worker joined, tiles at " + w.tile_endpoint + "; " +
                                       std::to_string(links_.size()) + " workers");
        continue;
      }
      auto it = links_.find(id);
      if (it == links_.end()) continue;  // not registered: it will re-register
      it->second.heard_ms = now_ms();    // any message counts as a heartbeat
      if (m.has_region_image()) on_region(m.region_image());
    }
  }

  // Workers silent for `liveness` intervals are gone: their frame is planned again without them.
  void reap(double t) {
    bool lost_in_frame = false;
    for (auto it = links_.begin(); it != links_.end();) {
      if (t - it->second.heard_ms > double(o_.heartbeat_ms) * o_.liveness) {
        log(kName, "warning", frame_ ? (long long)frame_->frame_id : -1, -1,
            "worker at " + it->second.tile_endpoint + " is silent: removed");
        if (frame_ && std::find(frame_->workers.begin(), frame_->workers.end(), it->first) !=
                          frame_->workers.end())
          lost_in_frame = true;
        it = links_.erase(it);
      } else {
        ++it;
      }
    }
    if (lost_in_frame) replan();
  }

  // The frame in flight starts again, before anything else queued.
  void replan() {
    Pending again = std::move(frame_->request);
    ++again.attempts;
    frame_.reset();
    queue_.push_front(std::move(again));
    ++replans_;
  }

  Dataset* dataset(const std::string& id, std::string& why) {
    auto it = datasets_.find(id);
    if (it != datasets_.end()) return &it->second;
    auto meta = read_meta(o_.data_dir + "/" + id + "/meta.json");
    if (!meta.ok()) {
      why = "unknown dataset '" + id + "': " + meta.message();
      return nullptr;
    }
    auto v = BrickedVolume::open(*meta, auto_brick_edge(meta->bits).edge);
    if (!v.ok()) {
      why = "dataset '" + id + "' cannot be read: " + v.message();
      return nullptr;
    }
    Dataset d;
    d.volume = std::move(*v);
    d.renderer = std::make_unique<Renderer>(*d.volume);
    return &datasets_.emplace(id, std::move(d)).first->second;
  }

  // A body sent with a request is the truth for its (id, version), even if it differs from what
  // was cached (a client that reuses a name): workers then get it again.
  void remember(const TfKey& key, const TransferFunction& body) {
    auto it = tfs_.find(key);
    if (it != tfs_.end()) {
      if (transfer_function_to_json(it->second) == transfer_function_to_json(body)) return;
      it->second = body;
      for (auto& [id, link] : links_) link.tfs_sent.erase(key);
      return;
    }
    if (tfs_.size() >= kMaxTransferFunctions) {
      tfs_.erase(tf_order_.front());
      tf_order_.pop_front();
    }
    tfs_.emplace(key, body);
    tf_order_.push_back(key);
  }

  // The caches afresh for `workers` (§6.2): R x B copies, round-robin with fair extra copies.
  // R is what the memory budgets allow: each worker has brick_slots(budget, largest brick)
  // slots and transit_slots of the same, the smallest budget for all. Not even one copy of every
  // brick fitting is an error naming the shortfall.
  Result<Holdings> placement(const Dataset& d, const std::vector<std::string>& workers) {
    const int n = int(workers.size()), bricks = int(d.volume->bricks().size());
    double r = std::clamp(o_.replication, 1.0, double(n));
    int64_t brick_bytes = 1, budget = 0;  // budget 0: none is set
    for (const Brick& b : d.volume->bricks())
      brick_bytes = std::max<int64_t>(brick_bytes, int64_t(d.volume->brick_bytes(b)));
    for (const std::string& id : workers)
      if (int64_t w = links_[id].memory_budget; w > 0) budget = budget > 0 ? std::min(budget, w) : w;
    if (budget > 0) {
      const int64_t slots = brick_slots(budget, brick_bytes);
      if (slots * n < bricks)
        return Status::error("the dataset's " + std::to_string(bricks) + " bricks of up to " +
                             std::to_string(brick_bytes >> 10) + " KiB do not fit in " +
                             std::to_string(n) + " workers' memory budgets (" +
                             std::to_string(slots) + " slots each)");
      double fits = double(slots * n) / bricks;
      if (fits < r) {
        log(kName, "warning", -1, -1,
            "memory budgets hold " + std::to_string(slots) + " bricks a worker: replication " +
                std::to_string(fits) + " instead of " + std::to_string(r));
        r = fits;
      }
    }
    Holdings h = *initial_placement(bricks, n, r);
    h.transit = budget > 0 ? int(transit_slots(budget, brick_bytes)) : 0;
    return h;
  }

  // Sessions take turns: the next frame is the oldest request of the session served longest ago;
  // a frame planned again goes first.
  void start_next() {
    auto next = queue_.begin();
    if (next->attempts == 0)
      for (auto it = queue_.begin(); it != queue_.end(); ++it)
        if (served_[it->session] < served_[next->session]) next = it;
    Pending p = std::move(*next);
    queue_.erase(next);
    served_[p.session] = ++turns_;
    if (served_.size() > 4096) served_.clear();  // forget departed sessions now and then
    const FrameRequest& req = p.request;
    if (links_.empty()) {
      reply_error(p.client, req.request_id, pb::ERROR_CODE_UNAVAILABLE, "no workers are connected");
      return;
    }
    std::string why;
    Dataset* d = dataset(req.dataset, why);
    if (!d) {
      reply_error(p.client, req.request_id, pb::ERROR_CODE_UNKNOWN_DATASET, why);
      return;
    }
    const TfKey key{req.transfer_function.id, req.transfer_function.version};
    if (req.transfer_function.body) remember(key, *req.transfer_function.body);
    auto tf = tfs_.find(key);
    if (tf == tfs_.end()) {
      reply_error(p.client, req.request_id, pb::ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION,
                  "transfer function '" + key.first + "' version " + std::to_string(key.second) +
                      " not known: send its body");
      return;
    }
    auto f = std::make_unique<InFlight>();
    f->frame_id = ++frames_;
    f->started_ms = now_ms();
    for (const auto& [id, w] : links_) f->workers.push_back(id);
    const int n = int(f->workers.size());
    // A changed set of workers starts the caches afresh: round-robin, extra copies for R > 1.
    // Each worker is then told all it holds, and drops the rest.
    const bool placed = d->placed_on != f->workers;
    if (placed) {
      auto h = placement(*d, f->workers);
      if (!h.ok()) {
        reply_error(p.client, req.request_id, pb::ERROR_CODE_UNAVAILABLE, h.message());
        return;
      }
      d->holdings = std::move(*h);
      d->placed_on = f->workers;
      d->history = {};
    }
    auto fp = d->renderer->footprints(req.camera, tf->second, req.settings);
    if (!fp.ok()) {
      reply_error(p.client, req.request_id, pb::ERROR_CODE_INVALID_REQUEST, fp.message());
      return;
    }
    f->plan = plan_frame(*fp, req.settings.width, req.settings.height, d->history, d->holdings,
                         o_.lb_threshold);
    for (int b : f->plan.front_to_back)
      if (f->plan.assignment.worker[b] >= 0)
        f->cluster.footprints.push_back({b, f->plan.assignment.worker[b], fp->rect[b]});
    f->planned_ms = now_ms();
    f->cluster.plan_ms = f->planned_ms - f->started_ms;
    f->cluster.estimated_balance = f->plan.assignment.estimated_balance;
    f->cluster.bricks_moved = int(f->plan.assignment.transfers.size());
    for (const Transfer& t : f->plan.assignment.transfers)
      f->cluster.brick_bytes += int64_t(d->volume->brick_bytes(d->volume->bricks()[t.brick]));
    f->regions.resize(n);
    f->received.assign(n, false);
    for (int w = 0; w < n; ++w) {
      pb::CoordinatorMessage m;
      pb::FramePlan* plan = m.mutable_frame_plan();
      plan->set_frame_id(f->frame_id);
      plan->set_worker(w);
      plan->set_dataset(req.dataset);
      plan->set_brick_edge(d->volume->edge());
      to_proto(req.camera, plan->mutable_camera());
      to_proto(req.settings, plan->mutable_settings());
      plan->mutable_transfer_function()->set_id(key.first);
      plan->mutable_transfer_function()->set_version(key.second);
      WorkerLink& link = links_[f->workers[w]];
      if (link.tfs_sent.insert(key).second)
        to_proto(tf->second, plan->mutable_transfer_function()->mutable_body());
      for (const PixelRect& r : f->plan.regions) to_proto(r, plan->add_regions());
      for (const std::string& id : f->workers) plan->add_tile_endpoints(links_[id].tile_endpoint);
      for (int b : f->plan.front_to_back) plan->add_front_to_back(b);
      for (int b : f->plan.projects[w]) plan->add_projects(b);
      if (placed)
        for (int b = 0; b < d->holdings.bricks(); ++b)
          if (d->holdings.held[w][b]) plan->add_holdings(b);
      for (const Transfer& t : f->plan.assignment.transfers)
        if (t.from == w || t.to == w) {
          auto* x = plan->add_transfers();
          x->set_brick(t.brick);
          x->set_from_worker(t.from);
          x->set_to_worker(t.to);
        }
      for (const Eviction& e : f->plan.assignment.evictions)
        if (e.worker == w) plan->add_evictions(e.brick);
      send_worker(f->workers[w], m);
    }
    f->tf = tf->second;
    f->request = std::move(p);
    frame_ = std::move(f);
  }

  void on_region(const pb::RegionImage& r) {
    if (!frame_ || r.frame_id() != frame_->frame_id) return;  // late, from a re-planned frame
    const int w = r.worker();
    if (w < 0 || w >= int(frame_->workers.size()) || frame_->received[w]) return;
    if (r.has_error() && r.error().code() == pb::ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION &&
        frame_->request.attempts < 3) {
      // The worker lost a body we sent (it restarted, or the plan was dropped): plan again with
      // every body resent to it.
      links_[frame_->workers[w]].tfs_sent.clear();
      replan();
      return;
    }
    if (r.has_error()) {
      finish_with_error(pb::ERROR_CODE_INTERNAL, "worker " + std::to_string(w) + ": " +
                                                     r.error().message());
      return;
    }
    const PixelRect& region = frame_->plan.regions[w];
    if (r.rgba().size() != size_t(region.width()) * region.height() * 8) {
      ++malformed_;
      finish_with_error(pb::ERROR_CODE_INTERNAL,
                        "worker " + std::to_string(w) + ": region image has " +
                            std::to_string(r.rgba().size() / 8) + " pixels, its rectangle " +
                            std::to_string(region.width() * region.height()));
      return;
    }
    std::vector<uint16_t>& halves = frame_->regions[w];
    halves.resize(r.rgba().size() / 2);
    std::memcpy(halves.data(), r.rgba().data(), halves.size() * 2);
    frame_->received[w] = true;
    Dataset& d = datasets_.at(frame_->request.request.dataset);
    std::vector<double>& cost = d.history.cost;  // sized by the plan
    for (int i = 0; i < r.bricks_size() && i < r.brick_cost_ns_size(); ++i)
      if (int b = r.bricks(i); b >= 0 && b < int(cost.size()))
        cost[b] = full_resolution_cost(r.brick_cost_ns(i), frame_->plan.level[b]);
    FrameStats s = frame_stats_from_proto(r.stats());
    frame_->stats.samples += s.samples;
    frame_->stats.samples_skipped += s.samples_skipped;
    frame_->stats.bricks_rendered += s.bricks_rendered;
    frame_->cluster.workers.push_back(from_proto(r.worker_stats()));
    frame_->cluster.tile_bytes += frame_->cluster.workers.back().tile_bytes;
    if (std::all_of(frame_->received.begin(), frame_->received.end(), [](bool b) { return b; }))
      finish();
  }

  void finish() {
    InFlight& f = *frame_;
    const FrameRequest& req = f.request.request;
    Dataset& d = datasets_.at(req.dataset);
    // Assembly and encoding. A composite frame at full density has nothing left to finish: its
    // regions go straight from half precision into the 8-bit frame, which is kept from frame to
    // frame (a fresh 8 MB float frame costs more in page faults than the JPEG encoding).
    double t0 = now_ms();
    const int W = req.settings.width, H = req.settings.height;
    rgb_.width = W, rgb_.height = H;
    rgb_.rgb.resize(size_t(W) * H * 3);
    if (req.settings.mode == Mode::composite && req.settings.resolution_level == 0) {
      for (size_t w = 0; w < f.regions.size(); ++w) halves_to_rgb8(f.regions[w], f.plan.regions[w], rgb_);
    } else {
      std::vector<ImageRGBA> images(f.regions.size());
      for (size_t w = 0; w < f.regions.size(); ++w) {
        images[w].resize(f.plan.regions[w].width(), f.plan.regions[w].height());
        (void)decode_region(f.regions[w], req.settings.mode, images[w]);  // sizes checked on arrival
      }
      ImageRGBA image;
      image.resize(W, H);
      assemble(images, f.plan.regions, image);
      d.renderer->finish(f.tf, req.settings, image);
      rgb_ = to_rgb8(image, {0, 0, 0});
    }
    auto bytes = req.format == ImageFormat::png
                     ? encode_png(rgb_)
                     : encode_jpeg(rgb_, req.jpeg_quality > 0 ? req.jpeg_quality : o_.jpeg_quality);
    f.cluster.encode_ms = now_ms() - t0;
    if (!bytes.ok()) {
      finish_with_error(pb::ERROR_CODE_INTERNAL, bytes.message());
      return;
    }
    double mx = 0, sum = 0;
    for (const WorkerStats& w : f.cluster.workers) {
      mx = std::max(mx, w.project_ms), sum += w.project_ms;
      f.stats.thread_busy_ms.push_back(w.project_ms);
    }
    f.cluster.measured_balance = mx > 0 ? sum / double(f.cluster.workers.size()) / mx : 1;
    f.stats.ms = now_ms() - f.started_ms;
    f.stats.threads = int(f.workers.size());
    f.stats.load_balance = f.cluster.measured_balance;
    pb::FrameResult r;
    r.set_request_id(req.request_id);
    r.set_image(bytes->data(), bytes->size());
    r.set_format(req.format == ImageFormat::png ? pb::IMAGE_FORMAT_PNG : pb::IMAGE_FORMAT_JPEG);
    r.set_width(req.settings.width);
    r.set_height(req.settings.height);
    to_proto(f.stats, r.mutable_stats());
    to_proto(f.cluster, r.mutable_stats());
    reply(f.request.client, r);
    frame_.reset();
  }

  void finish_with_error(pb::ErrorCode code, const std::string& why) {
    log(kName, "error", (long long)frame_->frame_id, -1, why);
    reply_error(frame_->request.client, frame_->request.request.request_id, code, why);
    frame_.reset();
  }

  const CoordinatorOptions& o_;
  const std::atomic<bool>& stop_;
  zmq::context_t ctx_;
  std::unique_ptr<ZapHandler> zap_;  // before the sockets: destroyed after them
  zmq::socket_t clients_, workers_;
  std::map<std::string, WorkerLink> links_;
  Image8 rgb_;  // the 8-bit frame, reused
  std::map<std::string, Dataset> datasets_;
  std::map<TfKey, TransferFunction> tfs_;
  std::deque<TfKey> tf_order_;  // oldest first, for eviction
  std::deque<Pending> queue_;
  std::map<std::string, uint64_t> served_;  // session -> turn it was last served
  uint64_t turns_ = 0;
  std::unique_ptr<InFlight> frame_;
  uint64_t frames_ = 0;
  int64_t malformed_ = 0, replans_ = 0;
};

}  // namespace

int run_coordinator(const CoordinatorOptions& options, const std::atomic<bool>& stop) {
  return run_process<Coordinator>(kName, options, stop);
}

}  // namespace ra
