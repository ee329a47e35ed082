// The in-process cluster the cluster's tests run: a CoordinatorCore and N WorkerCores in one
// process, every message between them encoded and decoded by the codec as the ZeroMQ shells do,
// on a virtual clock; a synthetic dataset on disk; and the single-process render to compare with.
#pragma once

#include <gtest/gtest.h>

#include <deque>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <thread>
#include <unistd.h>

#include "codec.h"
#include "coordinator_core.h"
#include "dynamic_resolution.h"
#include "worker_core.h"

namespace ra::test {

namespace fs = std::filesystem;

// A synthetic dataset written as DIR/vol/{vol.raw,meta.json}, as the processes read it.
struct DataDir {
  fs::path dir;
  Volume volume;

  explicit DataDir(const std::string& spec) {
    dir = fs::temp_directory_path() / ("ra_cores_test_" + std::to_string(::getpid()));
    fs::create_directories(dir / "vol");
    volume = std::move(*make_synthetic(spec));
    std::ofstream(dir / "vol" / "vol.raw", std::ios::binary)
        .write(reinterpret_cast<const char*>(volume.bytes.data()), std::streamsize(volume.bytes.size()));
    const Dims& d = volume.dims;
    std::ofstream(dir / "vol" / "meta.json")
        << "{\"name\": \"vol\", \"raw_file\": \"vol.raw\", \"dtype\": \"uint8\", \"dims\": [" << d[0]
        << ", " << d[1] << ", " << d[2] << "], \"spacing_mm\": [1, 1, 1]}";
  }
  ~DataDir() { fs::remove_all(dir); }
};

inline TransferFunction tf() {
  auto t = transfer_function_preset("viridis", 255);
  t->opacity = {{0, 0}, {30, 0}, {160, 0.2f}, {255, 0.6f}};
  return *t;
}

inline Image8 picture(const FrameResult& r) { return *decode_png(r.image); }

// The cluster on one thread. Workers are "w0".."wN-1" to the coordinator and tcp://wI to each
// other (tcp://wI:5000); a message is delivered after everything sent before it.
struct Cluster {
  CoordinatorCore coordinator;
  std::vector<std::unique_ptr<WorkerCore>> workers;
  std::vector<bool> alive;  // a dead worker receives nothing and sends nothing
  std::function<bool(const PeerMessage&)> drop_peer = [](const PeerMessage&) { return false; };
  std::function<void(int, const WorkerPlan&)> on_plan = [](int, const WorkerPlan&) {};  // before delivery
  // Sees every message's bytes as they go out: the sockets' traffic, e.g. a fuzzer's seeds.
  enum class Channel { request, result, to_worker, to_coordinator, to_peer };
  std::function<void(Channel, const std::string&)> tap = [](Channel, const std::string&) {};
  std::deque<std::function<void()>> mail;
  std::vector<FrameResult> results;
  double now = 0;

  // Bricks of 16 voxels, not the auto edge: the tests need many bricks on every machine.
  Cluster(const DataDir& data, int n, CoordinatorCoreOptions o = {}, WorkerCoreOptions wo = {})
      : coordinator((o.data_dir = data.dir.string(), o.brick_edge = 16, o)) {
    for (int w = 0; w < n; ++w) {
      wo.data_dir = data.dir.string();
      wo.threads = 1;
      workers.push_back(std::make_unique<WorkerCore>(wo, endpoint(w)));
      alive.push_back(true);
      from_worker(w, workers[w]->on_connect(now));
    }
    deliver();
  }

  static std::string endpoint(int w) { return "tcp://w" + std::to_string(w) + ":5000"; }
  static std::string routing_id(int w) { return "w" + std::to_string(w); }

  void from_coordinator(CoordinatorOutbox out) {
    for (auto& [id, m] : out.to_workers) {
      const int w = std::stoi(id.substr(1));
      std::string bytes = encode(m);
      tap(Channel::to_worker, bytes);
      mail.push_back([this, w, bytes = std::move(bytes)] {
        auto message = decode_coordinator_message(bytes);
        if (const auto* plan = std::get_if<WorkerPlan>(&*message)) on_plan(w, *plan);
        if (alive[w]) from_worker(w, workers[w]->on_coordinator(std::move(message), now));
      });
    }
    for (auto& [client, r] : out.to_clients) {
      std::string bytes = encode(r);
      tap(Channel::result, bytes);
      mail.push_back([this, bytes = std::move(bytes)] { results.push_back(*decode_frame_result(bytes)); });
    }
    for (EncodeJob& job : out.to_encode)  // the shell's encoder thread
      mail.push_back([this, job = std::move(job)]() mutable {
        std::string bytes = encode(encode_frame(job));
        tap(Channel::result, bytes);
        results.push_back(*decode_frame_result(bytes));
        coordinator.on_encoded(std::move(job.rgb));
      });
  }

  void from_worker(int w, WorkerOutbox out) {
    if (!alive[w]) return;
    for (const WorkerMessage& m : out.to_coordinator) {
      std::string bytes = encode(m);
      tap(Channel::to_coordinator, bytes);
      mail.push_back([this, w, bytes = std::move(bytes)] {
        from_coordinator(coordinator.on_worker(routing_id(w), decode_worker_message(bytes), now));
      });
    }
    for (const auto& [to, m] : out.to_peers) {
      if (drop_peer(m)) continue;
      const int peer = std::stoi(to.substr(7));
      std::string bytes = encode(m);
      tap(Channel::to_peer, bytes);
      mail.push_back([this, peer, bytes = std::move(bytes)] {
        if (alive[peer]) from_worker(peer, workers[peer]->on_peer(decode_peer_message(bytes), now));
      });
    }
  }

  void deliver() {
    while (!mail.empty()) {
      auto next = std::move(mail.front());
      mail.pop_front();
      next();
    }
  }

  void request(uint64_t id, const Camera& c, const RenderSettings& s, bool body = true,
               const std::string& session = "s", double timeout_ms = 0) {
    FrameRequest r;
    r.timeout_ms = timeout_ms;
    r.request_id = id;
    r.dataset = "vol";
    r.camera = c;
    r.settings = s;
    r.transfer_function = {"tf", 1, body ? std::optional(tf()) : std::nullopt};
    r.format = ImageFormat::png;
    r.session = session;
    const std::string bytes = encode(r);
    tap(Channel::request, bytes);
    from_coordinator(coordinator.on_request("client", decode_frame_request(bytes), now));
  }

  // Runs the clock (5 virtual ms a round) until `count` results have come, or `limit_ms` passed.
  void run(size_t count, double limit_ms = 60000) {
    const double end = now + limit_ms;
    while (results.size() < count && now < end) {
      from_coordinator(coordinator.tick(now));
      deliver();
      bool projecting = false;
      for (int w = 0; w < int(workers.size()); ++w)
        if (alive[w]) {
          from_worker(w, workers[w]->step(now));
          projecting = projecting || workers[w]->projecting();
        }
      deliver();
      if (projecting) std::this_thread::sleep_for(std::chrono::microseconds(200));
      now += 5;
    }
  }

  const FrameResult& result(uint64_t id) const {
    for (const FrameResult& r : results)
      if (r.request_id == id) return r;
    RA_CHECK(false);
  }

  Image8 frame(uint64_t id, const Camera& c, const RenderSettings& s) {
    request(id, c, s);
    run(results.size() + 1);
    RA_CHECK(!results.empty());
    const FrameResult& r = results.back();
    RA_CHECK(!r.error);
    return picture(r);
  }
};

inline Image8 single_process(const Volume& v, const Camera& c, const RenderSettings& s) {
  BrickedVolume b(v, 16);
  Renderer r(b);
  ImageRGBA img;
  RA_CHECK(r.render(c, tf(), s, img).ok());
  return to_rgb8(img, {0, 0, 0});
}

// The frame came back, and it is the single-process render of its camera (to one level of 255).
inline void expect_right(const FrameResult& r, const Volume& v, const Camera& c, const RenderSettings& s) {
  ASSERT_FALSE(r.error) << r.error->message;
  EXPECT_LE(max_channel_difference(single_process(v, c, s), picture(r)), 1);
}

inline RenderSettings small() {
  RenderSettings s;
  s.width = 96;
  s.height = 72;
  s.threads = 1;
  return s;
}

inline std::vector<Camera> cameras(const Volume& v, int n, unsigned seed = 5) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<Camera> out;
  for (int i = 0; i < n; ++i)
    out.push_back(orbit_camera(volume_box(v.dims, v.spacing), 360 * u(rng), 170 * u(rng) - 85,
                               0.6f + 1.5f * u(rng)));
  return out;
}

}  // namespace ra::test
