#include "coordinator_core.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "log.h"

namespace ra {
namespace {

constexpr const char* kName = "rendasunder-coordinator";

int64_t largest_brick_bytes(const BrickedVolume& volume) {
  int64_t bytes = 1;
  for (const Brick& b : volume.bricks()) bytes = std::max<int64_t>(bytes, int64_t(volume.brick_bytes(b)));
  return bytes;
}

}  // namespace

CoordinatorCore::CoordinatorCore(CoordinatorCoreOptions options) : o_(std::move(options)) {}
CoordinatorCore::~CoordinatorCore() = default;

CoordinatorOutbox CoordinatorCore::take() { return std::exchange(out_, {}); }

void CoordinatorCore::reply_error(const std::string& client, uint64_t request_id, ErrorCode code,
                                  const std::string& message) {
  FrameResult r;
  r.request_id = request_id;
  r.error = Error{code, message};
  out_.to_clients.emplace_back(client, std::move(r));
}

CoordinatorOutbox CoordinatorCore::on_request(const std::string& client,
                                              Result<FrameRequest> request, double now,
                                              uint64_t refused_id) {
  if (!request.ok()) {
    ++counters_.malformed;
    reply_error(client, refused_id, ErrorCode::invalid_request, request.message());
    return take();
  }
  const std::string session = client + "/" + request->session;
  const int of_session = int(std::count_if(queue_.begin(), queue_.end(),
                                           [&](const Pending& p) { return p.session == session; }));
  if (int(queue_.size()) >= o_.max_pending || of_session >= o_.max_pending_per_session)
    reply_error(client, request->request_id, ErrorCode::overloaded,
                "too many frames pending; retry later");
  else {
    const double deadline = request->timeout_ms > 0 ? now + request->timeout_ms : 0;
    queue_.push_back({client, session, std::move(*request), 0, deadline});
  }
  return take();
}

CoordinatorOutbox CoordinatorCore::on_worker(const std::string& worker,
                                             Result<WorkerMessage> message, double now) {
  if (!message.ok()) {
    ++counters_.malformed;
    log(kName, "warning", -1, -1, "dropped a message from a worker: " + message.message());
    return take();
  }
  if (const auto* r = std::get_if<Registration>(&*message)) {
    on_registration(worker, *r, now);
    return take();
  }
  auto it = links_.find(worker);
  if (it == links_.end()) return take();  // not registered: it will re-register
  it->second.heard_ms = now;              // any message counts as a heartbeat
  if (auto* r = std::get_if<RegionResult>(&*message)) on_region(worker, std::move(*r), now);
  return take();
}

void CoordinatorCore::on_registration(const std::string& id, const Registration& r, double now) {
  WorkerLink& w = links_[id];
  w = WorkerLink{r.tile_endpoint, r.threads, r.memory_budget_bytes, now, {}, false};
  out_.to_workers.emplace_back(
      id, Welcome{int(registrations_++), o_.heartbeat_ms, o_.liveness});
  log(kName, "info", -1, -1, "worker joined, tiles at " + w.tile_endpoint + "; " +
                                 std::to_string(links_.size()) + " workers");
}

CoordinatorOutbox CoordinatorCore::tick(double now) {
  if (now - last_beat_ >= o_.heartbeat_ms) {
    for (const auto& [id, w] : links_) out_.to_workers.emplace_back(id, Heartbeat{});
    last_beat_ = now;
    reap(now);
  }
  auto expired = [&](const Pending& p) { return p.deadline_ms > 0 && now > p.deadline_ms; };
  auto too_late = [](const Pending& p) {
    return "not rendered within the request's timeout of " +
           std::to_string(int64_t(p.request.timeout_ms)) + " ms";
  };
  if (frame_ && now - frame_->started_ms > kFrameTimeoutMs) {
    fail_frame(ErrorCode::internal, "frame timed out");
  } else if (frame_ && expired(frame_->request)) {
    ++counters_.expired;
    fail_frame(ErrorCode::deadline_exceeded, too_late(frame_->request));
  }
  for (auto it = queue_.begin(); it != queue_.end();) {
    if (!expired(*it)) {
      ++it;
      continue;
    }
    ++counters_.expired;
    if (it->pass >= 0) passes_.reset();
    reply_error(it->client, it->request.request_id, ErrorCode::deadline_exceeded, too_late(*it));
    it = queue_.erase(it);
  }
  while (!frame_ && start_next(now)) {
  }
  return take();
}

// Workers silent for `liveness` intervals are gone: their frame is planned again without them.
void CoordinatorCore::reap(double now) {
  bool lost_in_frame = false;
  for (auto it = links_.begin(); it != links_.end();) {
    if (now - it->second.heard_ms > double(o_.heartbeat_ms) * o_.liveness) {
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

// The frame in flight starts again, before anything else queued; a request planned kMaxAttempts
// times already fails instead (workers keep leaving).
void CoordinatorCore::replan() {
  if (frame_->request.attempts >= kMaxAttempts) {
    fail_frame(ErrorCode::unavailable, "the frame was planned " + std::to_string(kMaxAttempts + 1) +
                                           " times and workers kept leaving; retry later");
    return;
  }
  Pending again = std::move(frame_->request);
  ++again.attempts;
  frame_.reset();
  queue_.push_front(std::move(again));
  ++counters_.replans;
}

CoordinatorCore::DatasetState* CoordinatorCore::dataset(const std::string& id, std::string& why) {
  auto it = datasets_.find(id);
  if (it != datasets_.end()) return &it->second;
  auto d = open_dataset(o_.data_dir, id,
                        o_.brick_edge > 0 ? std::optional<int>(o_.brick_edge) : std::nullopt);
  if (!d.ok()) {
    why = d.message();
    return nullptr;
  }
  DatasetState state;
  state.data = std::move(*d);
  return &datasets_.emplace(id, std::move(state)).first->second;
}

// The workers that can take part in a frame of `d`: those whose memory budget (if any) holds
// at least one of its bricks. A worker announcing less (a misconfigured or rogue one) is left
// out, rather than making every placement fail.
std::vector<std::string> CoordinatorCore::usable_workers(const DatasetState& d) {
  const int64_t brick_bytes = largest_brick_bytes(*d.data.volume);
  std::vector<std::string> out;
  for (auto& [id, w] : links_) {
    if (w.memory_budget == 0 || brick_slots(w.memory_budget, brick_bytes) >= 1) {
      out.push_back(id);
    } else if (!w.told_too_small) {
      w.told_too_small = true;
      log(kName, "warning", -1, -1,
          "worker at " + w.tile_endpoint + ": its memory budget of " +
              std::to_string(w.memory_budget) + " bytes holds no brick; left out of frames");
    }
  }
  return out;
}

// What the object partition's tiles may take in each of `workers`: the smallest of their tile
// budgets; 0 where none has a memory budget.
int64_t CoordinatorCore::tile_bound(const std::vector<std::string>& workers) const {
  int64_t bound = 0;
  for (const std::string& id : workers)
    if (const int64_t b = links_.at(id).memory_budget; b > 0)
      bound = bound > 0 ? std::min(bound, tile_budget(b)) : tile_budget(b);
  return bound;
}

// The caches afresh for `workers` (§6.2): R x B copies, round-robin with fair extra copies.
// R is what the memory budgets allow: each worker has brick_slots(budget, largest brick)
// slots and transit_slots of the same, the smallest budget for all. Not even one copy of every
// brick fitting is an error naming the shortfall.
Result<Holdings> CoordinatorCore::placement(const DatasetState& d,
                                            const std::vector<std::string>& workers) {
  const BrickedVolume& volume = *d.data.volume;
  const int n = int(workers.size()), bricks = int(volume.bricks().size());
  double r = std::clamp(o_.replication, 1.0, double(n));
  const int64_t brick_bytes = largest_brick_bytes(volume);
  int64_t budget = 0;  // 0: none is set
  for (const std::string& id : workers)
    if (int64_t w = links_.at(id).memory_budget; w > 0) budget = budget > 0 ? std::min(budget, w) : w;
  if (budget > 0) {
    const int64_t slots = brick_slots(budget, brick_bytes);
    if (slots * n < bricks)
      return Status::error("the dataset's " + std::to_string(bricks) + " bricks of up to " +
                           std::to_string(brick_bytes >> 10) + " KiB do not fit in " +
                           std::to_string(n) + " workers' memory budgets (" +
                           std::to_string(slots) + " slots each)");
    const double fits = double(slots * n) / bricks;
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

// Strips of rows for a frame of `s`, each within slice_samples and slice_pixels; 1: in one go.
int CoordinatorCore::strips_for(const BrickedVolume& volume, const RenderSettings& s) const {
  const double pixels = double(s.width) * s.height;
  const double n = std::max(frame_samples_bound(volume, s) / o_.slice_samples,
                            pixels / double(std::max<int64_t>(o_.slice_pixels, 1)));
  return std::clamp(int(std::ceil(n)), 1, s.height);
}

// Its strips times the frames it averages.
int CoordinatorCore::passes_for(const BrickedVolume& volume, const FrameRequest& r) const {
  return strips_for(volume, r.settings) * std::max(r.accumulate, 1);
}

// A request that needs passes waits while another frame is in passes.
bool CoordinatorCore::waits(const Pending& p) {
  if (!passes_ || p.pass >= 0) return false;
  std::string why;
  const DatasetState* d = dataset(p.request.dataset, why);
  return d && (p.strips > 1 || passes_for(*d->data.volume, p.request) > 1);
}

// A yielding accumulation between two of its jittered frames (all strips of each so far done)
// while a newer request of its session is queued: it ends with the frames it has.
bool CoordinatorCore::superseded(const Pending& p) const {
  if (!p.request.yields || p.pass <= 0 || !passes_ || passes_->accumulate <= 1) return false;
  if (p.pass % passes_->strips != 0 || p.pass >= int(passes_->windows.size())) return false;
  return std::any_of(queue_.begin(), queue_.end(), [&](const Pending& q) {
    return q.session == p.session && q.pass < 0;
  });
}

// Sessions take turns: the next frame is the oldest request of the session served longest ago
// (a frame's next strip goes to the back of the queue); a frame planned again goes first. What
// it needs is resolved before it is planned. False: nothing can start now.
bool CoordinatorCore::start_next(double now) {
  if (queue_.empty() || encoding_ >= kMaxEncoding) return false;
  auto next = queue_.begin();
  if (next->attempts == 0) {
    next = queue_.end();
    for (auto it = queue_.begin(); it != queue_.end(); ++it)
      if (!waits(*it) && (next == queue_.end() || served_[it->session] < served_[next->session]))
        next = it;
    if (next == queue_.end()) return false;
  }
  Pending p = std::move(*next);
  queue_.erase(next);
  if (superseded(p)) {  // it waited its turn while its session asked for another frame
    answer_passes(p, now_ms(), now);
    return true;
  }
  served_[p.session] = ++turns_;
  if (served_.size() > 4096) served_.clear();  // forget departed sessions now and then
  const FrameRequest& req = p.request;
  if (links_.empty()) {
    reply_error(p.client, req.request_id, ErrorCode::unavailable, "no workers are connected");
    return true;
  }
  std::string why;
  DatasetState* d = dataset(req.dataset, why);
  if (!d) {
    reply_error(p.client, req.request_id, ErrorCode::unknown_dataset, why);
    return true;
  }
  if (const double samples = frame_samples_bound(*d->data.volume, req.settings) * req.accumulate;
      samples > o_.max_frame_samples) {
    char text[256];
    std::snprintf(text, sizeof text,
                  "the frame would take up to %.3g samples (%dx%d rays at step %g, %d frames%s), "
                  "more than the limit of %.3g: ask for a larger step or a smaller image",
                  samples, req.settings.width, req.settings.height, double(req.settings.step),
                  req.accumulate,
                  req.settings.filter == Filter::tricubic ? ", a tricubic sample counted as 8" : "",
                  o_.max_frame_samples);
    reply_error(p.client, req.request_id, ErrorCode::too_large, text);
    return true;
  }
  if (p.pass < 0) {
    const int n = std::max(strips_for(*d->data.volume, req.settings), p.strips),
              frames = std::max(req.accumulate, 1);
    if (n > 1 && req.settings.resolution_level > 0) {
      // Dynamic resolution's upsampling reads across strips: such a frame goes in one piece.
      reply_error(p.client, req.request_id, ErrorCode::too_large,
                  "a frame this large is rendered at full density only (resolution level 0)");
      return true;
    }
    if (n * frames > 1) {
      passes_ = std::make_unique<Passes>();
      passes_->started_ms = now;
      passes_->accumulate = frames;
      passes_->strips = n;
      const int64_t H = req.settings.height;
      for (int a = 1; a <= frames; ++a)
        for (int i = 0; i < n; ++i) {
          passes_->windows.push_back({0, int(H * i / n), req.settings.width, int(H * (i + 1) / n)});
          passes_->jitter.push_back(frames > 1 ? a : req.settings.jitter);
        }
      p.pass = 0;
    }
  }
  // Each client's transfer functions are its own: one cannot change what another's (id, version)
  // shows. Workers know each body by its id and the cache's serial for it.
  const TransferFunctionCache::Key key{p.client + '\0' + req.transfer_function.id,
                                       req.transfer_function.version};
  if (req.transfer_function.body) tfs_.put(key, *req.transfer_function.body);
  const TransferFunctionCache::Entry* tf = tfs_.find(key);
  if (!tf) {
    reply_error(p.client, req.request_id, ErrorCode::unknown_transfer_function,
                "transfer function '" + req.transfer_function.id + "' version " +
                    std::to_string(key.second) + " not known: send its body");
    if (p.pass >= 0) passes_.reset();
    return true;
  }
  start_frame(std::move(p), *d, tf->body, {req.transfer_function.id, tf->serial}, now);
  return true;
}

// Plans the frame over the workers connected now and sends each its part.
void CoordinatorCore::start_frame(Pending p, DatasetState& d, const TransferFunction& tf,
                                  TransferFunctionCache::Key tf_key, double now) {
  const FrameRequest& req = p.request;
  const double t0 = now_ms();  // the planning's own time, whatever clock `now` is on
  auto refuse = [&](ErrorCode code, const std::string& why) {
    if (p.pass >= 0) passes_.reset();
    reply_error(p.client, req.request_id, code, why);
  };
  auto f = std::make_unique<InFlight>();
  f->started_ms = now;
  f->settings = req.settings;
  PixelRect area{0, 0, req.settings.width, req.settings.height};
  if (p.pass >= 0) {
    area = f->settings.window = passes_->windows[size_t(p.pass)];
    f->settings.jitter = passes_->jitter[size_t(p.pass)];
  }
  f->workers = usable_workers(d);
  if (f->workers.empty()) {
    refuse(ErrorCode::unavailable,
           "no connected worker's memory budget holds a brick of dataset '" + req.dataset + "'");
    return;
  }
  // A changed set of workers starts the caches afresh: round-robin, extra copies for R > 1.
  // Each worker is then told all it holds, and drops the rest.
  const bool placed = d.placed_on != f->workers;
  if (placed) {
    auto h = placement(d, f->workers);
    if (!h.ok()) {
      refuse(ErrorCode::unavailable, h.message());
      return;
    }
    d.holdings = std::move(*h);
    d.placed_on = f->workers;
    d.history = {};
  }
  auto fp = d.data.renderer->footprints(req.camera, tf, f->settings);
  if (!fp.ok()) {
    refuse(ErrorCode::invalid_request, fp.message());
    return;
  }
  // The image partition where the request asks for one and every worker holds what the frame
  // samples: no tiles between workers, no composition, early termination across bricks. Else
  // the object partition, which moves bricks as the balance needs.
  if (f->settings.partition != Partition::object_blocked && replicated(*fp, d.holdings)) {
    f->settings.partition = f->cluster.partition = Partition::image_tiled;
    const std::pair<int, int> size{req.settings.width, req.settings.height};
    if (d.history.run_frame != size) {
      // Moving frames are smaller than the still one after them, of the same view: the cuts
      // start from their runs, resampled. From the bricks' estimates alone the first full frame
      // of a stop (the MRI at 1920x1080) was balanced 0.78-0.83; from the runs, 0.92-1.00.
      d.history.run_cost = resample_runs(d.history.run_cost, d.history.run_frame, size);
      d.history.run_frame = size;
    }
    f->plan = plan_image_frame(*fp, area, d.history, int(f->workers.size()));
    f->brick_cost.assign(d.data.volume->bricks().size(), 0);
    f->run_cost.assign(size_t((size.second + kBandRows - 1) / kBandRows), 0);
  } else {
    f->settings.partition = Partition::object_blocked;
    const int64_t bound = tile_bound(f->workers);
    // The plan changes the holdings and the history: with a bound, kept for a plan not sent.
    std::optional<std::pair<Holdings, BrickHistory>> before;
    if (bound > 0) before.emplace(d.holdings, d.history);
    f->plan = plan_frame(*fp, area, d.history, d.holdings, o_.lb_threshold);
    if (bound > 0) {
      const std::vector<int64_t> bytes = tile_bytes(*fp, f->plan, area);
      if (const int64_t most = *std::max_element(bytes.begin(), bytes.end()); most > bound) {
        d.holdings = std::move(before->first);
        d.history = std::move(before->second);
        if (placed) d.placed_on = {};  // placed again, and the workers told, when it is sent
        // In strips, each within the bound with room for its own plan's shares. (Not a re-plan:
        // it waits, as any request in passes does, while another frame is in passes.)
        const int strips = tile_strips(*fp, f->plan, area, bound / 2);
        if (p.pass < 0 && req.settings.resolution_level == 0 && strips > 0) {
          p.strips = std::max(2, strips);
          p.attempts = 0;
          queue_.push_front(std::move(p));
          return;
        }
        auto size = [](int64_t n) {  // in MiB, or KiB below one
          char s[32];
          if (n >= 1 << 20) std::snprintf(s, sizeof s, "%.1f MiB", double(n) / (1 << 20));
          else std::snprintf(s, sizeof s, "%.1f KiB", double(n) / 1024);
          return std::string(s);
        };
        char text[256];
        std::snprintf(text, sizeof text,
                      "the frame's tiles would take %s in a worker, more than the %s its memory "
                      "budget leaves for them%s: ask for a smaller image",
                      size(most).c_str(), size(bound).c_str(),
                      req.settings.resolution_level > 0 ? " (a reduced frame goes in one piece)" : "");
        refuse(ErrorCode::too_large, text);
        return;
      }
    }
  }
  f->frame_id = uint64_t(++counters_.frames);
  const Assignment& a = f->plan.assignment;
  for (int b : f->plan.front_to_back)
    if (a.worker[b] >= 0) f->cluster.footprints.push_back({b, a.worker[b], fp->rect[b]});
  f->cluster.plan_ms = now_ms() - t0;
  f->cluster.estimated_balance = a.estimated_balance;
  f->cluster.bricks_moved = int(a.transfers.size());
  const BrickedVolume& volume = *d.data.volume;
  for (const Transfer& t : a.transfers)
    f->cluster.brick_bytes += int64_t(volume.brick_bytes(volume.bricks()[t.brick]));
  f->regions.resize(f->workers.size());
  f->rgb8.resize(f->workers.size());
  f->received.assign(f->workers.size(), false);
  f->tf = tf;
  f->tf_key = std::move(tf_key);
  f->request = std::move(p);
  frame_ = std::move(f);
  send_plans(d, placed);
}

// A band the frame takes as it is comes in its 8 bits: a third of the bytes of half precision to
// send, read and check (800x600: 1.4 MB). The passes of a frame they are summed into keep the
// halves.
bool CoordinatorCore::bands_in_rgb8(const InFlight& f) const {
  return f.plan.by_image() && !(f.request.pass >= 0 && passes_ && passes_->accumulate > 1);
}

void CoordinatorCore::send_plans(const DatasetState& d, bool placed) {
  InFlight& f = *frame_;
  const FrameRequest& req = f.request.request;
  const TransferFunctionCache::Key& key = f.tf_key;
  const int n = int(f.workers.size());
  WorkerPlan common;
  common.frame_id = f.frame_id;
  common.dataset = req.dataset;
  common.brick_edge = d.data.volume->edge();
  common.camera = req.camera;
  common.settings = f.settings;
  common.transfer_function = {key.first, key.second, std::nullopt};
  common.regions = f.plan.regions;
  for (const std::string& id : f.workers) common.tile_endpoints.push_back(links_.at(id).tile_endpoint);
  common.front_to_back = f.plan.front_to_back;
  common.rgb8 = bands_in_rgb8(f);
  for (int w = 0; w < n; ++w) {
    WorkerPlan plan = common;
    plan.worker = w;
    if (links_.at(f.workers[w]).tfs_sent.insert(key).second) plan.transfer_function.body = f.tf;
    plan.projects = f.plan.projects[w];
    if (placed)
      for (int b = 0; b < d.holdings.bricks(); ++b)
        if (d.holdings.held[w][b]) plan.holdings.push_back(b);
    for (const Transfer& t : f.plan.assignment.transfers)
      if (t.from == w || t.to == w) plan.transfers.push_back(t);
    for (const Eviction& e : f.plan.assignment.evictions)
      if (e.worker == w) plan.evictions.push_back(e.brick);
    out_.to_workers.emplace_back(f.workers[w], std::move(plan));
  }
}

void CoordinatorCore::on_region(const std::string& id, RegionResult r, double now) {
  if (!frame_ || r.frame_id != frame_->frame_id) return;  // late, from a re-planned frame
  InFlight& f = *frame_;
  const int w = r.worker;
  // Only the worker the plan gave a region answers for it, once.
  if (w < 0 || w >= int(f.workers.size()) || f.workers[w] != id || f.received[w]) {
    ++counters_.malformed;
    return;
  }
  if (r.error && r.error->code == ErrorCode::unknown_transfer_function &&
      f.request.attempts < kMaxAttempts) {
    // The worker lost a body we sent (it restarted, or the plan was dropped): plan again with
    // every body resent to it.
    links_.at(id).tfs_sent.clear();
    replan();
    return;
  }
  if (r.error) {
    fail_frame(ErrorCode::internal, "worker " + std::to_string(w) + ": " + r.error->message);
    return;
  }
  const PixelRect& region = f.plan.regions[w];
  const bool rgb8 = bands_in_rgb8(f);  // the form the plan asked for
  const size_t got = rgb8 ? r.rgb8.size() / 3 : r.rgba.size() / 4;
  const char* form = rgb8 ? "8 bits" : "half precision";
  std::string wrong;
  if (!(rgb8 ? r.rgba.empty() : r.rgb8.empty()))
    wrong = std::string("region image not in ") + form + ", as planned";
  else if (got != size_t(region.width()) * region.height())
    wrong = "region image has " + std::to_string(got) + " pixels in " + form + ", its rectangle " +
            std::to_string(region.width() * region.height());
  if (!wrong.empty()) {
    ++counters_.malformed;
    fail_frame(ErrorCode::internal, "worker " + std::to_string(w) + ": " + wrong);
    return;
  }
  f.regions[w] = std::move(r.rgba);
  f.rgb8[w] = std::move(r.rgb8);
  f.received[w] = true;
  BrickHistory& history = datasets_.at(f.request.request.dataset).history;
  std::vector<double>& cost = history.cost;  // sized by the plan
  for (size_t i = 0; i < r.run_cost_ns.size(); ++i)  // the image partition's; of the plan's region
    if (size_t run = size_t(region.y0 / kBandRows) + i; run < f.run_cost.size())
      f.run_cost[run] += r.run_cost_ns[i];
  for (size_t i = 0; i < r.bricks.size(); ++i)
    if (int b = r.bricks[i]; b < int(cost.size())) {
      if (!f.plan.by_image())
        cost[b] = full_resolution_cost(r.brick_cost_ns[i], f.plan.level[b]);
      else
        f.brick_cost[b] += r.brick_cost_ns[i];  // a band's part of the brick
    }
  f.stats.samples += r.stats.samples;
  f.stats.samples_skipped += r.stats.samples_skipped;
  f.stats.bricks_rendered += r.stats.bricks_rendered;
  f.cluster.workers.push_back(r.worker_stats);
  f.cluster.tile_bytes += r.worker_stats.tile_bytes;
  if (!std::all_of(f.received.begin(), f.received.end(), [](bool b) { return b; })) return;
  if (f.plan.by_image()) {
    for (int b : f.plan.front_to_back)  // a brick behind opaque ones costs little, not nothing
      cost[b] = full_resolution_cost(std::max(f.brick_cost[b], 1.0), f.plan.level[b]);
    // The runs this frame (or pass) rendered, for the next one's cuts: half this frame's time,
    // half the last, so that one frame's noise (a core slowed by another tenant) moves the cuts
    // by half as much.
    history.run_cost.resize(f.run_cost.size(), 0);
    for (const PixelRect& band : f.plan.regions)
      for (int y = band.y0; y < band.y1; y += kBandRows - y % kBandRows) {
        double& run = history.run_cost[size_t(y / kBandRows)];
        const double measured = f.run_cost[size_t(y / kBandRows)];
        run = run > 0 ? 0.5 * (run + measured) : measured;
      }
  }
  finish(now);
}

// Worker w's region of the frame in flight, finished alone (at full density each pixel is; the
// image partition's workers send theirs finished).
ImageRGBA CoordinatorCore::finished_region(const InFlight& f, const DatasetState& d, size_t w) {
  const PixelRect& r = f.plan.regions[w];
  ImageRGBA image;
  image.resize(r.width(), r.height());
  (void)decode_region(f.regions[w], f.plan.by_image() ? Mode::composite : f.settings.mode, image);  // sizes checked on arrival
  if (f.plan.by_image()) return image;
  RenderSettings alone = f.settings;
  alone.width = r.width(), alone.height = r.height(), alone.window = {};
  d.data.renderer->finish(f.tf, alone, image);
  return image;
}

// The regions of the frame in flight into its 8-bit image (black background). Its buffer is
// reused from frame to frame: a fresh one costs more in page faults than the JPEG encoding.
void CoordinatorCore::regions_to_rgb8(const InFlight& f, const DatasetState& d, Image8& rgb) {
  const RenderSettings& s = f.settings;
  rgb.width = s.width, rgb.height = s.height;
  rgb.rgb.resize(size_t(s.width) * s.height * 3);
  const bool finished = f.plan.by_image();  // by the workers
  if (s.resolution_level > 0 && !finished) {  // upsampling reads across regions: the whole frame
    ImageRGBA& image = reduced_;
    image.reshape(s.width, s.height);  // the regions cover it
    for (size_t w = 0; w < f.regions.size(); ++w)
      decode_region_into(f.regions[w], f.plan.regions[w], s.mode, image);  // sizes checked on arrival
    d.data.renderer->finish(f.tf, s, image);
    rgb = to_rgb8(image, {0, 0, 0});
    return;
  }
  // At full density a pixel is finished alone: region by region. The image partition's bands
  // come finished in 8 bits (frames summed from passes go to add_regions); a composite region
  // has nothing left to finish either, and goes straight from half precision into the frame.
  for (size_t w = 0; w < f.regions.size(); ++w) {
    const PixelRect& r = f.plan.regions[w];
    if (bands_in_rgb8(f)) {  // sizes checked on arrival
      rgb8_into(reinterpret_cast<const uint8_t*>(f.rgb8[w].data()), r, rgb);
    } else if (s.mode == Mode::composite) {
      halves_to_rgb8(f.regions[w], r, rgb);
    } else {
      rgb8_into(to_rgb8(finished_region(f, d, w), {0, 0, 0}).rgb.data(), r, rgb);
    }
  }
}

void CoordinatorCore::finish(double now) {
  InFlight& f = *frame_;
  const DatasetState& d = datasets_.at(f.request.request.dataset);
  const double t0 = now_ms();
  if (f.request.pass < 0) {
    regions_to_rgb8(f, d, rgb_);
    answer(f.request, rgb_, std::move(f.stats), std::move(f.cluster), f.started_ms, t0, now);
    frame_.reset();
    return;
  }
  // A pass: into the frame's image (or its sum), its figures added to the frame's; the next pass
  // waits its turn at the back of the queue.
  Passes& st = *passes_;
  if (st.accumulate > 1) add_regions(f, d, st.sum);
  else regions_to_rgb8(f, d, st.rgb);
  st.stats.samples += f.stats.samples;
  st.stats.samples_skipped += f.stats.samples_skipped;
  st.stats.bricks_rendered += f.stats.bricks_rendered;
  ClusterStats& c = st.cluster;
  c.plan_ms += f.cluster.plan_ms;
  c.tile_bytes += f.cluster.tile_bytes;
  c.brick_bytes += f.cluster.brick_bytes;
  c.bricks_moved += f.cluster.bricks_moved;
  c.estimated_balance = f.cluster.estimated_balance;
  c.partition = f.cluster.partition;
  c.footprints.insert(c.footprints.end(), f.cluster.footprints.begin(), f.cluster.footprints.end());
  for (const WorkerStats& w : f.cluster.workers) {
    auto same = std::find_if(c.workers.begin(), c.workers.end(),
                             [&](const WorkerStats& x) { return x.worker == w.worker; });
    if (same == c.workers.end()) {
      c.workers.push_back(w);
      continue;
    }
    same->project_ms += w.project_ms, same->composite_ms += w.composite_ms;
    same->transfer_ms += w.transfer_ms, same->exchange_ms += w.exchange_ms;
    same->tile_bytes += w.tile_bytes;
    same->bricks += w.bricks;
  }
  Pending p = std::move(f.request);
  frame_.reset();
  if (++p.pass < int(st.windows.size()) && !superseded(p)) {
    queue_.push_back(std::move(p));
    return;
  }
  answer_passes(p, t0, now);
}

// The frame in passes answered: its strips, or the mean of the jittered frames rendered (all,
// or those before its session asked for another).
void CoordinatorCore::answer_passes(Pending& p, double t0, double now) {
  Passes& st = *passes_;
  if (st.accumulate > 1) {
    const int frames = p.pass / st.strips;
    if (frames < st.accumulate)
      log(kName, "info", -1, -1,
          "accumulation of session '" + p.request.session + "' ended after " +
              std::to_string(frames) + " of " + std::to_string(st.accumulate) +
              " frames: a newer frame of it is queued");
    const float scale = 1.f / float(frames);
    for (Rgba& px : st.sum.pixels) px = {px.r * scale, px.g * scale, px.b * scale, px.a * scale};
    st.rgb = to_rgb8(st.sum, {0, 0, 0});
  }
  answer(p, st.rgb, std::move(st.stats), std::move(st.cluster), st.started_ms, t0, now);
  passes_.reset();
}

// The finished regions of an averaged frame's pass added to the sum (full density only: each
// pixel is finished alone).
void CoordinatorCore::add_regions(const InFlight& f, const DatasetState& d, ImageRGBA& sum) const {
  const RenderSettings& s = f.settings;
  if (sum.width != s.width || sum.height != s.height) sum.resize(s.width, s.height);
  for (size_t w = 0; w < f.regions.size(); ++w) {
    const PixelRect& r = f.plan.regions[w];
    const ImageRGBA image = finished_region(f, d, w);
    for (int y = 0; y < r.height(); ++y)
      for (int x = 0; x < r.width(); ++x) {
        Rgba& a = sum.at(r.x0 + x, r.y0 + y);
        const Rgba& c = image.at(x, y);
        a = {a.r + c.r, a.g + c.g, a.b + c.b, a.a + c.a};
      }
  }
}

FrameResult encode_frame(EncodeJob& job) {
  FrameResult r = std::move(job.result);
  const double t0 = now_ms();
  auto bytes = r.format == ImageFormat::png ? encode_png(job.rgb) : encode_jpeg(job.rgb, job.jpeg_quality);
  if (!bytes.ok()) {
    log(kName, "error", -1, -1, bytes.message());
    FrameResult e;
    e.request_id = r.request_id;
    e.error = Error{ErrorCode::internal, bytes.message()};
    return e;
  }
  r.image = std::move(*bytes);
  r.cluster.encode_ms = now_ms() - t0;
  r.stats.ms += r.cluster.encode_ms;
  return r;
}

void CoordinatorCore::on_encoded(Image8 rgb) {
  encoding_ = std::max(encoding_ - 1, 0);
  if (rgb_.rgb.empty()) rgb_ = std::move(rgb);
}

// The finished frame, with its figures, goes to be encoded.
void CoordinatorCore::answer(const Pending& p, Image8& rgb, FrameStats stats,
                             ClusterStats cluster, double started_ms, double t0, double now) {
  const FrameRequest& req = p.request;
  cluster.assemble_ms = now_ms() - t0;
  double mx = 0, sum = 0;
  for (const WorkerStats& w : cluster.workers) {
    mx = std::max(mx, w.project_ms), sum += w.project_ms;
    stats.thread_busy_ms.push_back(w.project_ms);
  }
  cluster.measured_balance = mx > 0 ? sum / double(cluster.workers.size()) / mx : 1;
  stats.ms = now - started_ms + cluster.assemble_ms;
  stats.threads = int(cluster.workers.size());
  stats.load_balance = cluster.measured_balance;
  EncodeJob job;
  job.client = p.client;
  job.result.request_id = req.request_id;
  job.result.format = req.format;
  job.result.width = rgb.width;
  job.result.height = rgb.height;
  job.result.stats = std::move(stats);
  job.result.cluster = std::move(cluster);
  job.rgb = std::move(rgb);
  job.jpeg_quality = req.jpeg_quality > 0 ? req.jpeg_quality : o_.jpeg_quality;
  out_.to_encode.push_back(std::move(job));
  ++encoding_;
}

void CoordinatorCore::fail_frame(ErrorCode code, const std::string& why) {
  log(kName, "error", (long long)frame_->frame_id, -1, why);
  if (frame_->request.pass >= 0) passes_.reset();
  reply_error(frame_->request.client, frame_->request.request.request_id, code, why);
  frame_.reset();
}

// --- Dataset queries ---------------------------------------------------------------------------

namespace {

// meta.json's name as a reply carries it: control characters as spaces, cut to
// kMaxDatasetNameBytes on a character's boundary (names are UTF-8, as JSON is).
std::string reply_name(std::string name) {
  for (char& ch : name)
    if ((unsigned char)ch < 0x20 || ch == 0x7f) ch = ' ';
  if (name.size() > kMaxDatasetNameBytes) {
    size_t n = kMaxDatasetNameBytes;
    while (n > 0 && (static_cast<unsigned char>(name[n]) & 0xc0) == 0x80) --n;  // a continuation
    name.resize(n);
  }
  return name;
}

ServedDataset served(const std::string& id, const DatasetMeta& meta) {
  return {id, reply_name(meta.name), meta.dims, meta.spacing, meta.bits, std::nullopt};
}

}  // namespace

DatasetReply CoordinatorCore::on_query(Result<DatasetQuery> query, double now,
                                       uint64_t refused_id) {
  DatasetReply reply;
  if (!query.ok()) {
    ++counters_.malformed;
    reply.request_id = refused_id;
    reply.error = Error{ErrorCode::invalid_request, query.message()};
    return reply;
  }
  reply.request_id = query->request_id;
  const std::string& id = query->dataset;
  if (id.empty()) {
    const Listing& l = listing(now);
    reply.datasets = l.datasets;
    reply.truncated = l.truncated;
    return reply;
  }
  auto meta = read_meta(o_.data_dir + "/" + id + "/meta.json");
  std::string why = meta.ok() ? "" : "unknown dataset '" + id + "': " + meta.message();
  const DatasetState* d = meta.ok() ? dataset(id, why) : nullptr;
  if (!d) {
    reply.error = Error{ErrorCode::unknown_dataset, why};
    return reply;
  }
  const BrickedVolume& v = *d->data.volume;
  int lowest = v.value_max();
  for (const Brick& b : v.bricks()) lowest = std::min(lowest, b.min);
  ServedDataset s = served(id, *meta);
  s.values = ValueRange{uint16_t(lowest), uint16_t(v.value_max())};
  reply.datasets.push_back(std::move(s));
  return reply;
}

const CoordinatorCore::Listing& CoordinatorCore::listing(double now) {
  if (listing_ && now - listing_->scanned_ms < kListingMs) return *listing_;
  Listing l;
  l.scanned_ms = now;
  std::vector<std::string> ids;
  std::error_code ec;
  int seen = 0;
  for (std::filesystem::directory_iterator it(o_.data_dir, ec), end; !ec && it != end;
       it.increment(ec)) {
    if (++seen > kMaxListingEntries) {
      l.truncated = true;
      break;
    }
    std::string name = it->path().filename().string();
    if (is_plain_id(name)) ids.push_back(std::move(name));
  }
  std::sort(ids.begin(), ids.end());
  for (const std::string& id : ids) {
    auto meta = read_meta(o_.data_dir + "/" + id + "/meta.json");
    if (!meta.ok()) continue;  // not a dataset, or a broken one (its frames say why)
    if (l.datasets.size() == kMaxDatasetsListed) {
      l.truncated = true;
      break;
    }
    l.datasets.push_back(served(id, *meta));
  }
  listing_ = std::move(l);
  return *listing_;
}

}  // namespace ra
