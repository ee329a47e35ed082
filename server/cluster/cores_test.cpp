// The coordinator's and workers' real logic, without sockets: a CoordinatorCore and N
// WorkerCores in one process, every message between them encoded and decoded by the codec as the
// ZeroMQ shells do, on a virtual clock. Frames must equal the single-process render, also when a
// worker is lost mid-frame, a worker forgets its transfer functions, bricks sent between workers
// never arrive, or a forged region comes from the wrong worker.
#include "cluster_harness.h"

namespace ra {
namespace {

using namespace test;

TEST(ClusterCores, FramesEqualTheSingleProcessRender) {
  DataDir data("blobs:64");
  for (int n : {1, 2, 3, 7}) {
    Cluster cluster(data, n);
    uint64_t id = 0;
    for (const Camera& c : cameras(data.volume, 4)) {
      Image8 got = cluster.frame(++id, c, small());
      ASSERT_LE(max_channel_difference(single_process(data.volume, c, small()), got), 1)
          << n << " workers";
      EXPECT_EQ(int(cluster.results.back().cluster.workers.size()), n);
    }
    EXPECT_EQ(cluster.coordinator.counters().malformed, 0);
  }
}

// The image partition where every worker holds every brick: each traces its band, no tile goes
// between workers, and the frame is the single process's image partition. With fewer copies
// than workers the object partition serves the same request.
TEST(ClusterCores, ReplicatedDatasetsArePartitionedByImage) {
  DataDir data("blobs:64");
  RenderSettings s = small();
  s.partition = Partition::image_tiled;
  for (int n : {1, 2, 3, 7}) {  // 7 bands over 72 rows: 5 runs of 16, and 2 bands empty
    CoordinatorCoreOptions o;
    o.replication = n;
    Cluster cluster(data, n, o);
    std::vector<Partition> planned;
    cluster.on_plan = [&](int, const WorkerPlan& p) {
      planned.push_back(p.settings.partition);
      EXPECT_TRUE(p.rgb8);  // finished bands in the frame's 8 bits
    };
    uint64_t id = 0;
    for (const Camera& c : cameras(data.volume, 4)) {
      Image8 got = cluster.frame(++id, c, s);
      ASSERT_EQ(max_channel_difference(single_process(data.volume, c, s), got), 0) << n << " workers";
      const ClusterStats& stats = cluster.results.back().cluster;
      EXPECT_EQ(int(stats.workers.size()), n);
      EXPECT_EQ(stats.partition, Partition::image_tiled);
      EXPECT_EQ(stats.tile_bytes, 0);
      EXPECT_EQ(stats.bricks_moved, 0);
    }
    EXPECT_EQ(planned, std::vector<Partition>(planned.size(), Partition::image_tiled));
    EXPECT_EQ(cluster.coordinator.counters().malformed, 0);
  }
  CoordinatorCoreOptions o;
  o.replication = 1;
  Cluster cluster(data, 2, o);
  std::vector<Partition> planned;
  cluster.on_plan = [&](int, const WorkerPlan& p) { planned.push_back(p.settings.partition); };
  const Camera c = cameras(data.volume, 1)[0];
  Image8 got = cluster.frame(1, c, s);
  RenderSettings object = s;
  object.partition = Partition::object_blocked;
  EXPECT_LE(max_channel_difference(single_process(data.volume, c, object), got), 1);
  EXPECT_GT(cluster.results.back().cluster.tile_bytes, 0);
  EXPECT_EQ(cluster.results.back().cluster.partition, Partition::object_blocked);
  EXPECT_EQ(planned, std::vector<Partition>(2, Partition::object_blocked));
}

// The bands follow the work: with the volume low on the screen, the top band reaches below the
// middle, before any cost is measured (by footprints) and after (by the bands' measured costs).
TEST(ClusterCores, ImageBandsFollowTheWork) {
  DataDir data("blobs:64");
  RenderSettings s = small();
  s.partition = Partition::image_tiled;
  Cluster cluster(data, 2);
  std::vector<std::vector<PixelRect>> regions;
  cluster.on_plan = [&](int w, const WorkerPlan& p) {
    if (w == 0) regions.push_back(p.regions);
  };
  Camera c = orbit_camera(volume_box(data.volume.dims, data.volume.spacing), 20, 10, 1.5f);
  const Vec3 lift = c.up * 30.f;  // the eye above the volume's centre: it shows low
  c.eye = c.eye + lift, c.center = c.center + lift;
  for (uint64_t id = 1; id <= 3; ++id) cluster.frame(id, c, s);
  ASSERT_EQ(regions.size(), 3u);
  for (const auto& r : regions) {
    EXPECT_GT(r[0].y1, s.height / 2);
    EXPECT_EQ(r[0].y1 % kBandRows, 0);
    EXPECT_EQ(r[0].y0, 0);
    EXPECT_EQ(r[0].y1, r[1].y0);
    EXPECT_EQ(r[1].y1, s.height);
  }
}

// A worker that dies after its plan came: the coordinator hears nothing from it for `liveness`
// intervals, removes it and plans the frame again over the others.
TEST(ClusterCores, AWorkerLostMidFrameIsPlannedAround) {
  DataDir data("blobs:64");
  Cluster cluster(data, 3);
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(1, c, small());
  cluster.alive[1] = false;  // it has its plan, and answers nothing from now on
  cluster.run(1);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_FALSE(cluster.results[0].error) << cluster.results[0].error->message;
  EXPECT_EQ(cluster.coordinator.workers(), 2);
  EXPECT_EQ(cluster.coordinator.counters().replans, 1);
  EXPECT_EQ(cluster.results[0].cluster.workers.size(), 2u);
  expect_right(cluster.results[0], data.volume, c, small());
  // The next frame needs no re-plan.
  cluster.frame(2, c, small());
  EXPECT_EQ(cluster.coordinator.counters().replans, 1);
  // So with the image partition.
  RenderSettings s = small();
  s.partition = Partition::image_tiled;
  cluster.request(3, c, s);
  cluster.alive[0] = false;
  cluster.run(3);
  ASSERT_EQ(cluster.results.size(), 3u);
  expect_right(cluster.results[2], data.volume, c, s);
  EXPECT_EQ(cluster.coordinator.workers(), 1);
  EXPECT_EQ(cluster.coordinator.counters().replans, 2);
}

// A worker that forgot the transfer functions it was sent (its cache is new) answers
// UNKNOWN_TRANSFER_FUNCTION; the coordinator plans again with the body resent to it.
TEST(ClusterCores, AForgottenTransferFunctionIsResent) {
  DataDir data("blobs:64");
  Cluster cluster(data, 2);
  const auto cams = cameras(data.volume, 2);
  cluster.frame(1, cams[0], small());
  WorkerCoreOptions wo;
  wo.data_dir = data.dir.string();
  wo.threads = 1;
  cluster.workers[1] = std::make_unique<WorkerCore>(wo, Cluster::endpoint(1));  // no Register
  cluster.request(2, cams[1], small(), /*body=*/false);
  cluster.run(2);
  ASSERT_EQ(cluster.results.size(), 2u);
  ASSERT_FALSE(cluster.results[1].error) << cluster.results[1].error->message;
  EXPECT_EQ(cluster.coordinator.counters().replans, 1);
  expect_right(cluster.results[1], data.volume, cams[1], small());
}

// Bricks the plan moves between workers never arrive: the receivers read them from the dataset
// file after WorkerCore::kAwaitMs, and the pictures stay right.
TEST(ClusterCores, BricksThatNeverArriveAreReadFromTheFile) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.replication = 1;      // one copy of each brick: balancing moves them
  o.lb_threshold = 0.95;  // the planner moves bricks at almost any imbalance
  Cluster cluster(data, 3, o);
  int dropped = 0;
  cluster.drop_peer = [&](const PeerMessage& m) {
    dropped += std::holds_alternative<BrickTransfer>(m);
    return std::holds_alternative<BrickTransfer>(m);
  };
  int moved = 0;
  uint64_t id = 0;
  for (const Camera& c : cameras(data.volume, 8, 9)) {
    Image8 got = cluster.frame(++id, c, small());
    moved += cluster.results.back().cluster.bricks_moved;
    ASSERT_LE(max_channel_difference(single_process(data.volume, c, small()), got), 1);
  }
  EXPECT_GT(moved, 0);
  EXPECT_GT(dropped, 0);  // some of the moved bricks had been read, so they were sent
}

// A brick the plan moves from a worker that has never read it (it holds it, but no frame of its
// has projected it) is not sent, since the receiver reads the file as fast: the sender says so at
// once, and the receiver does not wait out kAwaitMs for it.
TEST(ClusterCores, ABrickItsSenderNeverReadIsNotAwaited) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.replication = 1;      // one copy of each brick: balancing moves them
  o.lb_threshold = 0.95;  // the planner moves bricks at almost any imbalance
  Cluster cluster(data, 3, o);
  int declined = 0, moved = 0;
  cluster.drop_peer = [&](const PeerMessage& m) {
    const auto* t = std::get_if<BrickTransfer>(&m);
    declined += t && t->voxels.empty();
    return false;
  };
  uint64_t id = 0;
  for (const Camera& c : cameras(data.volume, 8, 9)) {
    Image8 got = cluster.frame(++id, c, small());
    moved += cluster.results.back().cluster.bricks_moved;
    for (const WorkerStats& w : cluster.results.back().cluster.workers)
      EXPECT_LT(w.transfer_ms, WorkerCore::kAwaitMs) << "frame " << id << ", worker " << w.worker;
    ASSERT_LE(max_channel_difference(single_process(data.volume, c, small()), got), 1);
  }
  EXPECT_GT(moved, 0);
  EXPECT_GT(declined, 0);
}

// Only the worker a plan gave a region answers for it: a region claiming another's index is
// dropped and counted, and the frame completes from the real ones.
TEST(ClusterCores, ARegionFromTheWrongWorkerIsRefused) {
  DataDir data("blobs:64");
  Cluster cluster(data, 2);
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(1, c, small());
  cluster.from_coordinator(cluster.coordinator.tick(cluster.now));  // the plans go out
  RegionResult forged;
  forged.frame_id = 1;
  forged.worker = 1;
  forged.rect = {0, 0, 1, 1};
  forged.rgba.assign(4, 0);
  cluster.from_coordinator(cluster.coordinator.on_worker(
      Cluster::routing_id(0), decode_worker_message(encode(WorkerMessage{forged})), cluster.now));
  cluster.run(1);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_FALSE(cluster.results[0].error);
  EXPECT_EQ(cluster.coordinator.counters().malformed, 1);
  expect_right(cluster.results[0], data.volume, c, small());
}

// The image partition's bands come in 8 bits, as planned, except for a frame summed from passes
// (ClusterCores.AnAccumulatedFrameIsTheMeanOfItsJitteredFrames): a band in half precision where
// 8 bits were asked for, though of the right size, fails the frame and is counted.
TEST(ClusterCores, ABandInTheFormNotPlannedIsRefused) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.replication = 2;
  Cluster cluster(data, 2, o);
  RenderSettings s = small();
  s.partition = Partition::image_tiled;
  std::vector<WorkerPlan> plans;
  cluster.tap = [&](Cluster::Channel c, const std::string& bytes) {
    if (c == Cluster::Channel::to_worker)
      if (auto m = decode_coordinator_message(bytes); m.ok() && std::holds_alternative<WorkerPlan>(*m))
        plans.push_back(std::get<WorkerPlan>(*m));
  };
  cluster.request(1, cameras(data.volume, 1)[0], s);
  cluster.from_coordinator(cluster.coordinator.tick(cluster.now));  // the plans go out
  ASSERT_EQ(plans.size(), 2u);
  EXPECT_TRUE(plans[0].rgb8 && plans[1].rgb8);
  RegionResult halves;
  halves.frame_id = plans[0].frame_id;
  halves.worker = 0;
  halves.rect = plans[0].regions[0];
  halves.rgba.assign(size_t(halves.rect.width()) * halves.rect.height() * 4, 0);
  cluster.from_coordinator(cluster.coordinator.on_worker(
      Cluster::routing_id(0), decode_worker_message(encode(WorkerMessage{halves})), cluster.now));
  cluster.run(1);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_TRUE(cluster.results[0].error);
  EXPECT_NE(cluster.results[0].error->message.find("worker 0: region image not in 8 bits, as planned"),
            std::string::npos) << cluster.results[0].error->message;
  EXPECT_EQ(cluster.coordinator.counters().malformed, 1);
}

// A frame whose workers stay alive but never finish fails after kFrameTimeoutMs.
TEST(ClusterCores, AFrameThatNeverEndsTimesOut) {
  DataDir data("blobs:64");
  Cluster cluster(data, 2);
  cluster.drop_peer = [](const PeerMessage& m) { return std::holds_alternative<TileBatch>(m); };
  cluster.request(1, cameras(data.volume, 1)[0], small());
  cluster.run(1, 2 * kFrameTimeoutMs);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_TRUE(cluster.results[0].error);
  EXPECT_EQ(cluster.results[0].error->code, ErrorCode::internal);
  EXPECT_GE(cluster.now, kFrameTimeoutMs);
}

// Requests beyond a session's bound are told to retry; malformed ones get INVALID_REQUEST; an
// unknown dataset or transfer function is named.
TEST(ClusterCores, RequestsTheCoordinatorRefuses) {
  DataDir data("blobs:32");
  CoordinatorCoreOptions o;
  o.max_pending_per_session = 2;
  Cluster cluster(data, 1, o);
  const Camera c = cameras(data.volume, 1)[0];
  for (uint64_t id = 1; id <= 3; ++id) cluster.request(id, c, small());
  cluster.deliver();
  ASSERT_EQ(cluster.results.size(), 1u);
  EXPECT_EQ(cluster.results[0].request_id, 3u);
  EXPECT_EQ(cluster.results[0].error->code, ErrorCode::overloaded);
  cluster.run(3);
  EXPECT_FALSE(cluster.results[1].error);
  EXPECT_FALSE(cluster.results[2].error);

  cluster.from_coordinator(cluster.coordinator.on_request("client", decode_frame_request("junk"), 0));
  cluster.deliver();
  EXPECT_EQ(cluster.results.back().error->code, ErrorCode::invalid_request);

  FrameRequest r;
  r.request_id = 9;
  r.dataset = "nothing";
  r.camera = c;
  r.transfer_function = {"tf", 1, tf()};
  cluster.from_coordinator(cluster.coordinator.on_request("client", r, cluster.now));
  cluster.run(5);
  EXPECT_EQ(cluster.results.back().error->code, ErrorCode::unknown_dataset);
  EXPECT_NE(cluster.results.back().error->message.find("unknown dataset 'nothing'"), std::string::npos);

  cluster.request(10, c, small(), /*body=*/false);  // (tf, 1) is known by now
  r.dataset = "vol";
  r.request_id = 11;
  r.transfer_function = {"never-sent", 1, std::nullopt};
  cluster.from_coordinator(cluster.coordinator.on_request("client", r, cluster.now));
  cluster.run(7);
  EXPECT_FALSE(cluster.result(10).error);
  EXPECT_EQ(cluster.result(11).error->code, ErrorCode::unknown_transfer_function);
}

// Sessions take turns: with one session's requests queued first, another's still comes second.
TEST(ClusterCores, SessionsTakeTurns) {
  DataDir data("blobs:32");
  Cluster cluster(data, 1);
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(1, c, small(), true, "a");
  cluster.request(2, c, small(), true, "a");
  cluster.request(3, c, small(), true, "a");
  cluster.request(4, c, small(), true, "b");
  cluster.run(4);
  ASSERT_EQ(cluster.results.size(), 4u);
  std::vector<uint64_t> order;
  for (const FrameResult& r : cluster.results) order.push_back(r.request_id);
  EXPECT_EQ(order, (std::vector<uint64_t>{1, 4, 2, 3}));
}

// A tile piece that lies outside the receiver's region (a forged y0 near INT_MIN) is dropped and
// counted; the frame is still right.
TEST(ClusterCores, APieceOutsideTheRegionIsDropped) {
  DataDir data("blobs:64");
  Cluster cluster(data, 2);
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(1, c, small());
  cluster.from_coordinator(cluster.coordinator.tick(cluster.now));
  cluster.deliver();  // the plans are there
  TileBatch forged{1, 1, {}, false};
  forged.pieces.push_back({0, {0, INT32_MIN, 1, INT32_MIN + 1}, std::vector<uint16_t>(4, 0x3c00)});
  cluster.from_worker(0, cluster.workers[0]->on_peer(
                             decode_peer_message(encode(PeerMessage{forged})), cluster.now));
  cluster.run(1);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_FALSE(cluster.results[0].error);
  EXPECT_EQ(cluster.workers[0]->malformed(), 1);
  expect_right(cluster.results[0], data.volume, c, small());
}

// A frame that times out while its projection runs ends cleanly: the worker's reply waits for
// the projection, and the tiles it writes outlive it (AddressSanitizer checks this build).
TEST(ClusterCores, AFrameTimedOutMidProjectionEndsCleanly) {
  DataDir data("blobs:64");
  Cluster cluster(data, 1);
  RenderSettings big = small();
  big.width = 1600;
  big.height = 1200;
  cluster.request(1, cameras(data.volume, 1)[0], big);
  cluster.from_coordinator(cluster.coordinator.tick(cluster.now));
  cluster.deliver();  // the plan is there, and the projection starts with it
  ASSERT_TRUE(cluster.workers[0]->projecting());
  WorkerOutbox out = cluster.workers[0]->step(cluster.now + kFrameTimeoutMs + 1);
  EXPECT_FALSE(cluster.workers[0]->projecting());
  ASSERT_EQ(out.to_coordinator.size(), 1u);
  const auto* r = std::get_if<RegionResult>(&out.to_coordinator[0]);
  ASSERT_TRUE(r && r->error);
  EXPECT_NE(r->error->message.find("gave up waiting"), std::string::npos);
}

// A frame priced above the limit is refused at once, TOO_LARGE, naming the bound; it is never
// planned, so the next request is served at once.
TEST(ClusterCores, AFramePricedAboveTheLimitIsRefused) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.max_frame_samples = 1e7;
  Cluster cluster(data, 2, o);
  const Camera c = cameras(data.volume, 1)[0];
  RenderSettings costly = small();
  costly.width = 4096;
  costly.height = 4096;
  costly.step = 0.01f;
  cluster.request(1, c, costly);
  cluster.request(2, c, small(), true, "other");
  cluster.run(2);
  ASSERT_EQ(cluster.results.size(), 2u);
  ASSERT_TRUE(cluster.result(1).error);
  EXPECT_EQ(cluster.result(1).error->code, ErrorCode::too_large);
  EXPECT_NE(cluster.result(1).error->message.find("4096x4096 rays at step 0.01, 1 frames"), std::string::npos);
  expect_right(cluster.result(2), data.volume, c, small());
  EXPECT_EQ(cluster.coordinator.counters().frames, 1);
}

// Workers that keep leaving mid-frame: the request is planned again kMaxAttempts times, then
// fails UNAVAILABLE instead of looping.
TEST(ClusterCores, RePlansAreCapped) {
  DataDir data("blobs:64");
  Cluster cluster(data, CoordinatorCore::kMaxAttempts + 2);
  uint64_t last_killed = 0;
  cluster.on_plan = [&](int w, const WorkerPlan& plan) {  // each frame loses its first worker
    if (plan.frame_id != last_killed) cluster.alive[w] = false, last_killed = plan.frame_id;
  };
  cluster.request(1, cameras(data.volume, 1)[0], small());
  cluster.run(1);
  ASSERT_EQ(cluster.results.size(), 1u);
  ASSERT_TRUE(cluster.results[0].error);
  EXPECT_EQ(cluster.results[0].error->code, ErrorCode::unavailable);
  EXPECT_EQ(cluster.coordinator.counters().replans, CoordinatorCore::kMaxAttempts);
  EXPECT_EQ(cluster.coordinator.counters().frames, CoordinatorCore::kMaxAttempts + 1);
}

// The bound is the rays times a ray through the whole diagonal: exact for a known case.
TEST(ClusterCores, TheFrameBoundCountsRaysAndTheDiagonal) {
  auto empty = make_synthetic("empty:101");  // 101^3 voxels of unit spacing
  ASSERT_TRUE(empty.ok());
  BrickedVolume v(*empty, 16);
  RenderSettings s;
  s.width = 100;
  s.height = 10;
  s.step = 0.5f;
  EXPECT_NEAR(frame_samples_bound(v, s), 1000 * (100 * std::sqrt(3.0) / 0.5 + 1), 1);
  s.resolution_level = 3;
  EXPECT_NEAR(frame_samples_bound(v, s), 1000 * ray_share(3) * (100 * std::sqrt(3.0) / 0.5 + 1), 1);
  // A tricubic sample reads 8 times the voxels: it counts as 8 against the limit.
  s.filter = Filter::tricubic;
  EXPECT_NEAR(frame_samples_bound(v, s), 8 * 1000 * ray_share(3) * (100 * std::sqrt(3.0) / 0.5 + 1), 8);
}

// A costly frame goes in strips of rows, one a turn: its picture is the single-process render,
// and frames asked for after its first strip started come back before it, another session's
// and its own session's alike.
TEST(ClusterCores, ACostlyFrameGoesInStripsAndOthersTakeTurns) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.slice_pixels = 96 * 12;  // small() in 6 strips
  for (Mode mode : {Mode::composite, Mode::mip}) {
    Cluster cluster(data, 2, o);
    RenderSettings s = small(), tiny = small();
    s.mode = tiny.mode = mode;
    tiny.width = 32, tiny.height = 24;
    const Camera c = cameras(data.volume, 1)[0];
    cluster.request(1, c, s, true, "a");
    cluster.from_coordinator(cluster.coordinator.tick(cluster.now));  // its first strip starts
    cluster.deliver();
    cluster.request(2, c, tiny, true, "b");
    cluster.request(3, c, tiny, true, "a");
    cluster.run(3);
    ASSERT_EQ(cluster.results.size(), 3u);
    std::vector<uint64_t> order;
    for (const FrameResult& r : cluster.results) order.push_back(r.request_id);
    EXPECT_EQ(order, (std::vector<uint64_t>{2, 3, 1}));
    expect_right(cluster.result(1), data.volume, c, s);
    expect_right(cluster.result(2), data.volume, c, tiny);
    EXPECT_EQ(cluster.coordinator.counters().frames, 6 + 2);
    EXPECT_EQ(cluster.result(1).width, 96);
    EXPECT_GT(cluster.result(1).stats.samples, 0);
  }
}

// Strips and dynamic resolution do not mix (its upsampling reads across strips): TOO_LARGE.
TEST(ClusterCores, AReducedFrameTooLargeForOnePieceIsRefused) {
  DataDir data("blobs:32");
  CoordinatorCoreOptions o;
  o.slice_pixels = 1000;
  Cluster cluster(data, 1, o);
  RenderSettings s = small();
  s.resolution_level = 2;
  cluster.request(1, cameras(data.volume, 1)[0], s);
  cluster.run(1);
  ASSERT_TRUE(cluster.results.at(0).error);
  EXPECT_EQ(cluster.results[0].error->code, ErrorCode::too_large);
  EXPECT_NE(cluster.results[0].error->message.find("full density"), std::string::npos);
}

// The object partition's tiles stay within an eighth of each worker's memory budget: a frame
// whose plan would take more goes in strips, its picture the single-process render; a reduced
// frame, which goes in one piece, is refused TOO_LARGE. Without budgets, nothing changes.
TEST(ClusterCores, TilesPastTheWorkersBudgetsGoInStrips) {
  DataDir data("blobs:64");  // 64 bricks of edge 16, 19^3 bytes each with their borders
  CoordinatorCoreOptions o;
  o.replication = 1;
  WorkerCoreOptions wo;
  wo.memory_budget_bytes = 2000000;  // 218 slots; tiles 250 KB, of the ~0.9 MiB a worker's would take
  const Camera c = cameras(data.volume, 1)[0];
  for (int64_t budget : {int64_t(0), wo.memory_budget_bytes}) {
    wo.memory_budget_bytes = budget;
    Cluster cluster(data, 2, o, wo);
    int widest = 0;  // the tallest window a plan asked for
    cluster.on_plan = [&](int, const WorkerPlan& p) {
      const PixelRect w = p.settings.window;
      widest = std::max(widest, w.empty() ? p.settings.height : w.height());
    };
    cluster.request(1, c, small());
    cluster.run(1);
    expect_right(cluster.result(1), data.volume, c, small());
    EXPECT_EQ(cluster.results[0].cluster.partition, Partition::object_blocked);
    if (budget == 0) {
      EXPECT_EQ(cluster.coordinator.counters().frames, 1);
      EXPECT_EQ(widest, 72);
      continue;
    }
    EXPECT_GT(cluster.coordinator.counters().frames, 1);
    EXPECT_LT(widest, 72);
    RenderSettings reduced = small();
    reduced.resolution_level = 2;
    cluster.request(2, c, reduced);
    cluster.run(2);
    ASSERT_TRUE(cluster.result(2).error);
    EXPECT_EQ(cluster.result(2).error->code, ErrorCode::too_large);
    EXPECT_NE(cluster.result(2).error->message.find("tiles would take"), std::string::npos)
        << cluster.result(2).error->message;
    // The bound, an eighth of 2 000 000 bytes, in KiB: under a MiB, "0.2 MiB" said too little.
    EXPECT_NE(cluster.result(2).error->message.find("more than the 244.1 KiB"), std::string::npos)
        << cluster.result(2).error->message;
  }
}

// A request past its timeout is dropped, DEADLINE_EXCEEDED, in flight, between its strips or
// still queued; the next frame in strips is served whole.
TEST(ClusterCores, RequestsPastTheirTimeoutAreDropped) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.slice_pixels = 96 * 12;
  Cluster cluster(data, 2, o);
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(1, c, small(), true, "a", /*timeout_ms=*/12);  // strips outlast it
  cluster.request(2, c, small(), true, "b", /*timeout_ms=*/1);   // never starts in time
  cluster.run(2);
  ASSERT_EQ(cluster.results.size(), 2u);
  for (uint64_t id : {1, 2}) {
    ASSERT_TRUE(cluster.result(id).error) << id;
    EXPECT_EQ(cluster.result(id).error->code, ErrorCode::deadline_exceeded) << id;
    EXPECT_NE(cluster.result(id).error->message.find("timeout"), std::string::npos);
  }
  EXPECT_EQ(cluster.coordinator.counters().expired, 2);
  cluster.request(3, c, small(), true, "a");
  cluster.run(3);
  expect_right(cluster.result(3), data.volume, c, small());
}

// A new plan stops the projection under way: the coordinator dropped a costly frame at its
// timeout, and the next frame is served without waiting for the old one's minutes of work.
TEST(ClusterCores, ANewPlanStopsTheProjectionUnderWay) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.max_frame_samples = o.slice_samples = 1e15;
  o.slice_pixels = int64_t(1) << 40;
  Cluster cluster(data, 1, o);
  const Camera c = cameras(data.volume, 1)[0];
  RenderSettings costly = small();
  costly.width = costly.height = 1024;
  costly.step = 0.01f;  // some 10^10 samples: minutes on one thread
  costly.ert = 1;
  cluster.request(1, c, costly, true, "a", /*timeout_ms=*/50);
  cluster.request(2, c, small(), true, "b");
  cluster.run(2, kFrameTimeoutMs / 2);  // well before a worker would give up on its own
  ASSERT_EQ(cluster.results.size(), 2u);
  EXPECT_EQ(cluster.result(1).error->code, ErrorCode::deadline_exceeded);
  expect_right(cluster.result(2), data.volume, c, small());
}

// Tile pieces go in batches of bounded size: a frame whose pieces for one worker come to more
// than max_batch_bytes arrives in several, and is still right.
TEST(ClusterCores, TilePiecesGoInBatchesOfBoundedSize) {
  DataDir data("blobs:64");
  WorkerCoreOptions wo;
  wo.max_batch_bytes = 16 << 10;
  Cluster cluster(data, 2, {}, wo);
  int64_t batches = 0, largest = 0;
  cluster.drop_peer = [&](const PeerMessage& m) {
    if (const auto* b = std::get_if<TileBatch>(&m)) {
      ++batches;
      int64_t bytes = 0;
      for (const TilePiece& p : b->pieces) bytes += int64_t(p.rgba.size() * 2);
      if (b->pieces.size() > 1) largest = std::max(largest, bytes);
    }
    return false;
  };
  const Camera c = cameras(data.volume, 1)[0];
  Image8 got = cluster.frame(1, c, small());
  EXPECT_LE(max_channel_difference(single_process(data.volume, c, small()), got), 1);
  EXPECT_GT(batches, 2 * 2);  // more than one a worker pair
  EXPECT_LE(largest, wo.max_batch_bytes);
}

// A client cannot change what another client's transfer function shows: the same (id, version)
// with another body from another client is that client's own. Before, it replaced the first
// client's body, and its next frames showed the other's colours.
TEST(ClusterCores, TransferFunctionsAreEachClientsOwn) {
  DataDir data("blobs:64");
  Cluster cluster(data, 2);
  const Camera c = cameras(data.volume, 1)[0];
  expect_right((cluster.frame(1, c, small()), cluster.result(1)), data.volume, c, small());
  FrameRequest r;
  r.request_id = 2;
  r.dataset = "vol";
  r.camera = c;
  r.settings = small();
  TransferFunction other = tf();
  other.opacity = {{0, 0.9f}, {255, 0.9f}};
  r.transfer_function = {"tf", 1, other};
  r.format = ImageFormat::png;
  cluster.from_coordinator(cluster.coordinator.on_request("mallory", r, cluster.now));
  cluster.run(2);
  ASSERT_FALSE(cluster.result(2).error);
  cluster.request(3, c, small(), /*body=*/false);  // the first client's ("tf", 1), as it was
  cluster.run(3);
  expect_right(cluster.result(3), data.volume, c, small());
  EXPECT_GT(max_channel_difference(picture(cluster.result(2)), picture(cluster.result(3))), 50);
}

// An accumulated frame is the mean of its jittered frames (1..N), in strips or not, composite or
// MIP: the single-process renders averaged.
TEST(ClusterCores, AnAccumulatedFrameIsTheMeanOfItsJitteredFrames) {
  DataDir data("blobs:64");
  for (auto [slice_pixels, partition] : {std::pair{int64_t(1) << 30, Partition::object_blocked},
                                         {int64_t(96 * 24), Partition::object_blocked},
                                         {int64_t(1) << 30, Partition::image_tiled},
                                         {int64_t(96 * 24), Partition::image_tiled}}) {
    CoordinatorCoreOptions o;
    o.slice_pixels = slice_pixels;
    o.replication = 2;  // the image partition where it is asked for
    Cluster cluster(data, 2, o);
    std::set<bool> in_8_bits;  // the plans': the bands are summed in half precision
    cluster.on_plan = [&](int, const WorkerPlan& p) { in_8_bits.insert(p.rgb8); };
    const Camera c = cameras(data.volume, 1)[0];
    for (Mode mode : {Mode::composite, Mode::mip}) {
      RenderSettings s = small();
      s.mode = mode;
      s.partition = partition;
      FrameRequest r;
      r.request_id = uint64_t(mode == Mode::mip) + 1;
      r.dataset = "vol";
      r.camera = c;
      r.settings = s;
      r.transfer_function = {"tf", 1, tf()};
      r.format = ImageFormat::png;
      r.accumulate = 4;
      cluster.from_coordinator(cluster.coordinator.on_request("client", r, cluster.now));
      cluster.run(r.request_id);
      const FrameResult& got = cluster.result(r.request_id);
      ASSERT_FALSE(got.error) << got.error->message;
      BrickedVolume b(data.volume, 16);
      Renderer one(b);
      ImageRGBA mean;  // the frames coloured one by one (MIP), as the cluster's passes are
      ASSERT_TRUE(one.render_accumulated(c, tf(), s, 4, mean).ok());
      EXPECT_LE(max_channel_difference(to_rgb8(mean, {0, 0, 0}), picture(got)), 1)
          << "mode " << int(mode) << ", slice " << slice_pixels;
      s.jitter = 0;
      EXPECT_GT(max_channel_difference(single_process(data.volume, c, s), picture(got)), 0);
      EXPECT_EQ(got.cluster.partition, partition);
    }
    EXPECT_EQ(in_8_bits, std::set<bool>{false});
  }
}

// A live view's accumulation (yields) ends at the end of a jittered frame once its session asks
// for another frame, answered with the mean of the frames it has, and the newer frame comes next;
// a snapshot's (not yielding) renders all it asked for, the newer frame taking its turn between
// them; another session's request ends no accumulation.
TEST(ClusterCores, AYieldingAccumulationEndsWhenItsSessionAsksForAnother) {
  DataDir data("blobs:64");
  CoordinatorCoreOptions o;
  o.replication = 2;  // the image partition
  const Camera c = cameras(data.volume, 1)[0];
  const RenderSettings s = small();
  struct Case {
    bool yields;
    const char* other;  // the session of the frame asked for while the accumulation renders
    int frames;         // rendered, the accumulation's and the other one
    std::vector<uint64_t> order;
    int averaged;  // frames in the accumulation's mean
  };
  for (const Case& k : {Case{true, "a", 2, {1, 2}, 1}, Case{false, "a", 5, {2, 1}, 4},
                        Case{true, "b", 5, {2, 1}, 4}}) {
    Cluster cluster(data, 2, o);
    FrameRequest r;
    r.request_id = 1;
    r.dataset = "vol";
    r.camera = c;
    r.settings = s;
    r.transfer_function = {"tf", 1, tf()};
    r.format = ImageFormat::png;
    r.session = "a";
    r.accumulate = 4;
    r.yields = k.yields;
    cluster.from_coordinator(cluster.coordinator.on_request("client", r, cluster.now));
    cluster.from_coordinator(cluster.coordinator.tick(cluster.now));  // its first frame starts
    cluster.deliver();
    cluster.request(2, c, s, true, k.other);
    cluster.run(2);
    const std::string what = std::string(k.yields ? "yielding" : "not yielding") + ", other " + k.other;
    ASSERT_EQ(cluster.results.size(), 2u) << what;
    std::vector<uint64_t> order;
    for (const FrameResult& x : cluster.results) order.push_back(x.request_id);
    EXPECT_EQ(order, k.order) << what;
    EXPECT_EQ(cluster.coordinator.counters().frames, k.frames) << what;
    const FrameResult& got = cluster.result(1);
    ASSERT_FALSE(got.error) << what << ": " << got.error->message;
    BrickedVolume b(data.volume, 16);
    Renderer one(b);
    ImageRGBA mean;  // of jittered frames 1..averaged
    RenderSettings first = s;
    first.jitter = 1;  // the first of them, alone
    ASSERT_TRUE(one.render_accumulated(c, tf(), k.averaged > 1 ? s : first, k.averaged, mean).ok());
    EXPECT_LE(max_channel_difference(to_rgb8(mean, {0, 0, 0}), picture(got)), 1) << what;
    expect_right(cluster.result(2), data.volume, c, s);
  }
}

// Gradient opacity (in the transfer function), a clip box and the tricubic filter (in the
// settings) reach every worker: each frame equals the single-process render, and the box keeps
// bricks out of the plans.
TEST(ClusterCores, GradientOpacityAndClipBoxFramesEqualTheSingleProcessRender) {
  DataDir data("blobs:64");
  TransferFunction faded = tf();
  faded.gradient_opacity = {{0, 0.05f}, {5, 0.2f}, {20, 1}};
  RenderSettings boxed = small();
  boxed.clip_box = {true, {10.3f, 0, 5}, {40, 63, 50.5f}};
  boxed.clip = {{1, 1, 0}, 80};
  for (int n : {1, 3}) {
    Cluster cluster(data, n);
    uint64_t id = 0;
    for (const Camera& c : cameras(data.volume, 3))
      for (int feature : {0, 1, 2}) {  // gradient opacity, clip box and plane, tricubic
        RenderSettings s = feature == 1 ? boxed : small();
        if (feature == 2) s.filter = Filter::tricubic, s.shading = true;
        const TransferFunction& t = feature ? tf() : faded;
        FrameRequest r;
        r.request_id = ++id;
        r.dataset = "vol";
        r.camera = c;
        r.settings = s;
        r.transfer_function = {feature ? "tf" : "faded", 1, t};
        r.format = ImageFormat::png;
        cluster.from_coordinator(cluster.coordinator.on_request("client", r, cluster.now));
        cluster.run(id);
        const FrameResult& got = cluster.result(id);
        ASSERT_FALSE(got.error) << got.error->message;
        BrickedVolume b(data.volume, 16);
        Renderer one(b);
        ImageRGBA expected;
        auto stats = one.render(c, t, s, expected);
        ASSERT_TRUE(stats.ok());
        EXPECT_LE(max_channel_difference(to_rgb8(expected, {0, 0, 0}), picture(got)), 1)
            << n << " workers, feature " << feature;
        EXPECT_GT(max_channel_difference(single_process(data.volume, c, small()), picture(got)), 8)
            << "the feature changes the picture";
        if (feature == 1) {
          EXPECT_GT(stats->bricks_clipped, 0);
          // No worker projects a brick outside the box.
          EXPECT_LE(got.stats.bricks_rendered, int(b.bricks().size()) - stats->bricks_clipped);
        }
      }
  }
}

// --- Dataset queries, through the codec as the coordinator's shell passes them ------------------

DatasetReply ask(CoordinatorCore& core, const DatasetQuery& q, double now) {
  const std::string bytes = encode(q);
  RA_CHECK(is_dataset_query(bytes));
  auto query = decode_dataset_query(bytes);
  const uint64_t refused = query.ok() ? 0 : dataset_query_id(bytes);
  auto reply = decode_dataset_reply(encode(core.on_query(std::move(query), now, refused)));
  if (!reply.ok()) {
    ADD_FAILURE() << "the client refuses the coordinator's reply: " << reply.message();
    return {q.request_id, Error{ErrorCode::internal, reply.message()}, {}, false};
  }
  return std::move(*reply);
}

// DIR/ID/meta.json of a plain raw dataset; the listing reads no voxels.
void write_meta(const fs::path& dir, const std::string& id, const std::string& json_name) {
  fs::create_directories(dir / id);
  std::ofstream(dir / id / "meta.json")
      << "{\"name\": \"" << json_name << "\", \"raw_file\": \"v.raw\", \"dtype\": \"uint16\", "
      << "\"dims\": [4, 5, 6], \"spacing_mm\": [0.5, 1, 2]}";
}

TEST(ClusterCores, ADatasetQueryDescribesTheDataset) {
  DataDir data("blobs:32");
  Cluster cluster(data, 2);
  DatasetReply r = ask(cluster.coordinator, {11, "vol"}, cluster.now);
  ASSERT_FALSE(r.error) << r.error->message;
  EXPECT_EQ(r.request_id, 11u);
  ASSERT_EQ(r.datasets.size(), 1u);
  const ServedDataset& d = r.datasets[0];
  EXPECT_EQ(d.id, "vol");
  EXPECT_EQ(d.name, "vol");
  EXPECT_EQ(d.dims, data.volume.dims);
  EXPECT_EQ(d.bits, 8);
  EXPECT_EQ(d.spacing.x, 1);
  ASSERT_TRUE(d.values);
  const auto [lo, hi] = std::minmax_element(data.volume.bytes.begin(), data.volume.bytes.end());
  EXPECT_EQ(d.values->min, *lo);
  EXPECT_EQ(d.values->max, *hi);
  // The dataset it opened serves the frames that follow.
  const Camera c = cameras(data.volume, 1)[0];
  cluster.request(12, c, small());
  cluster.run(1);
  expect_right(cluster.result(12), data.volume, c, small());
  // An unknown dataset is UNKNOWN_DATASET, named; a bad id is refused for its request's id.
  r = ask(cluster.coordinator, {13, "nope"}, cluster.now);
  ASSERT_TRUE(r.error);
  EXPECT_EQ(r.error->code, ErrorCode::unknown_dataset);
  EXPECT_NE(r.error->message.find("unknown dataset 'nope'"), std::string::npos) << r.error->message;
  EXPECT_EQ(r.request_id, 13u);
  r = ask(cluster.coordinator, {14, "../vol"}, cluster.now);
  ASSERT_TRUE(r.error);
  EXPECT_EQ(r.error->code, ErrorCode::invalid_request);
  EXPECT_EQ(r.request_id, 14u);
  EXPECT_EQ(cluster.coordinator.counters().malformed, 1);
}

TEST(ClusterCores, TheListingIsOfTheDatasetsServed) {
  DataDir data("blobs:32");
  CoordinatorCoreOptions o;
  o.data_dir = data.dir.string();
  CoordinatorCore core(o);
  write_meta(data.dir, "ab", "A \\u001b[2J name");  // a control character, as JSON escapes it
  write_meta(data.dir, ".hidden", "hidden");
  write_meta(data.dir, "has space", "spaced");  // no client can ask for it
  fs::create_directories(data.dir / "empty");   // no meta.json
  fs::create_directories(data.dir / "broken");
  std::ofstream(data.dir / "broken" / "meta.json") << "{not json";
  std::ofstream(data.dir / "file.txt") << "x";
  DatasetReply r = ask(core, {1, ""}, 0);
  ASSERT_FALSE(r.error);
  EXPECT_FALSE(r.truncated);
  ASSERT_EQ(r.datasets.size(), 2u);
  EXPECT_EQ(r.datasets[0].id, "ab");  // sorted by id
  EXPECT_EQ(r.datasets[0].name, "A  [2J name");
  EXPECT_EQ(r.datasets[0].dims, (Dims{4, 5, 6}));
  EXPECT_EQ(r.datasets[0].bits, 16);
  EXPECT_EQ(r.datasets[0].spacing.z, 2);
  EXPECT_FALSE(r.datasets[0].values);  // a listing opens no dataset
  EXPECT_EQ(r.datasets[1].id, "vol");
  // The directory is scanned again only after kListingMs.
  write_meta(data.dir, "new", "new");
  EXPECT_EQ(ask(core, {2, ""}, CoordinatorCore::kListingMs - 1).datasets.size(), 2u);
  EXPECT_EQ(ask(core, {3, ""}, CoordinatorCore::kListingMs).datasets.size(), 3u);
}

TEST(ClusterCores, TheListingIsBounded) {
  DataDir data("blobs:32");
  CoordinatorCoreOptions o;
  o.data_dir = data.dir.string();
  CoordinatorCore core(o);
  std::string long_name;
  for (int i = 0; i < 150; ++i) long_name += "\xe2\x82\xac";  // 450 bytes of UTF-8
  for (int i = 0; i < 300; ++i) write_meta(data.dir, "d" + std::to_string(1000 + i), long_name);
  DatasetReply r = ask(core, {1, ""}, 0);  // decoded: the names were cut on a character's boundary
  ASSERT_FALSE(r.error) << r.error->message;
  EXPECT_TRUE(r.truncated);
  ASSERT_EQ(r.datasets.size(), kMaxDatasetsListed);
  EXPECT_EQ(r.datasets.front().id, "d1000");
  EXPECT_EQ(r.datasets.front().name, long_name.substr(0, 255));  // 85 characters of 3 bytes
  // Past kMaxListingEntries of the directory the scan stops.
  for (int i = 0; i < 300; ++i) fs::remove_all(data.dir / ("d" + std::to_string(1000 + i)));
  for (int i = 1; i < CoordinatorCore::kMaxListingEntries; ++i)  // and "vol"
    fs::create_directories(data.dir / ("x" + std::to_string(i)));
  r = ask(core, {2, ""}, CoordinatorCore::kListingMs);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(r.datasets.size(), 1u);
  fs::create_directories(data.dir / "x0");
  EXPECT_TRUE(ask(core, {3, ""}, 2 * CoordinatorCore::kListingMs).truncated);
}

// A worker projects on one thread for its life, a job at a time, and sets a job's result before
// it wakes the shell: woken, the shell finds the result ready (it once came a poll interval
// later, 2 ms a frame).
TEST(WorkerProjector, AResultIsReadyWhenTheShellIsWoken) {
  constexpr int kJobs = 3;
  std::array<std::future<Result<FrameStats>>, kJobs> results;
  std::array<std::promise<void>, kJobs> stored;  // results[job] holds the job's future
  std::array<std::promise<bool>, kJobs> woken;   // and was ready when the shell was woken
  std::atomic<int> job{0};
  Projector projector([&] {
    const int j = job.load();
    woken[j].set_value(results[j].wait_for(std::chrono::seconds(0)) == std::future_status::ready);
  });
  std::vector<std::thread::id> ran_on;
  for (int j = 0; j < kJobs; ++j) {
    job = j;
    results[j] = projector.run([&, j]() -> Result<FrameStats> {
      stored[j].get_future().wait();
      ran_on.push_back(std::this_thread::get_id());
      FrameStats stats;
      stats.samples = j + 1;
      return stats;
    });
    stored[j].set_value();
    EXPECT_TRUE(woken[j].get_future().get()) << "job " << j;
    EXPECT_EQ(results[j].get()->samples, j + 1);
  }
  ASSERT_EQ(ran_on.size(), size_t(kJobs));
  for (const std::thread::id& id : ran_on) EXPECT_EQ(id, ran_on[0]);
  EXPECT_NE(ran_on[0], std::this_thread::get_id());
}

}  // namespace
}  // namespace ra
