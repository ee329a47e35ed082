// A cluster frame run in one process: N workers, each with its own renderer, projecting only the
// bricks the plan gives them, trading tile pieces as the ZeroMQ workers will, compositing their
// regions; the coordinator assembles. The picture must equal the single-process render.
#include "frame.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <numeric>
#include <random>

namespace ra {
namespace {

// A history of these measured brick costs, and nothing else.
BrickHistory measured(std::vector<double> cost) {
  BrickHistory h;
  h.cost = std::move(cost);
  return h;
}

struct Cluster {
  const BrickedVolume& volume;
  Renderer coordinator;
  std::vector<std::unique_ptr<Renderer>> workers;
  Holdings holdings;
  BrickHistory history;
  int transfers = 0;

  Cluster(const BrickedVolume& v, int n, double replication) : volume(v), coordinator(v) {
    for (int w = 0; w < n; ++w) workers.push_back(std::make_unique<Renderer>(v));
    holdings = *initial_placement(int(v.bricks().size()), n, replication);
  }

  Image8 frame(const Camera& c, const TransferFunction& tf, const RenderSettings& s,
               double threshold) {
    auto fp = coordinator.footprints(c, tf, s);
    RA_CHECK(fp.ok());
    FramePlan plan = plan_frame(*fp, {0, 0, s.width, s.height}, history, holdings, threshold);
    transfers += int(plan.assignment.transfers.size());
    const int n = int(workers.size());
    std::vector<std::vector<TilePiece>> inbox(n);
    history.cost.assign(volume.bricks().size(), 0);
    for (int w = 0; w < n; ++w) {
      for (int b : plan.projects[w]) RA_CHECK(holdings.held[w][b]);  // only bricks it holds
      std::vector<BrickTile> tiles;
      RA_CHECK(workers[w]->project(c, tf, s, plan.projects[w], tiles).ok());
      for (const BrickTile& t : tiles) {
        history.cost[t.brick] = full_resolution_cost(t.cost_ns, plan.level[t.brick]);
        std::vector<TilePiece> pieces = split_tile(t, plan.regions, s.mode);
        for (int to = 0; to < n; ++to)
          if (!pieces[to].rgba.empty()) inbox[to].push_back(std::move(pieces[to]));
      }
    }
    std::vector<ImageRGBA> regions;
    for (int w = 0; w < n; ++w) regions.push_back(composite_region({}, inbox[w], plan, w, s.mode));
    ImageRGBA image;
    image.resize(s.width, s.height);
    assemble(regions, plan.regions, image);
    coordinator.finish(tf, s, image);
    return to_rgb8(image, {0, 0, 0});
  }
};

std::vector<Camera> cameras(const VolumeBox& box, int n) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<Camera> out;
  for (int i = 0; i < n; ++i) {
    Camera c = orbit_camera(box, 360 * u(rng), 170 * u(rng) - 85, 0.4f + 2.5f * u(rng),
                            20 + 50 * u(rng));
    if (i % 4 == 3) {  // from inside, looking anywhere
      c.eye = box.lo + mul(Vec3{u(rng), u(rng), u(rng)}, box.hi - box.lo);
      c.center = c.eye + Vec3{u(rng) - 0.5f, u(rng) - 0.5f, u(rng) - 0.5f};
    }
    if (validate(c).ok()) out.push_back(c);
    else --i;
  }
  return out;
}

TransferFunction tf() {
  auto t = transfer_function_preset("viridis", 255);
  t->opacity = {{0, 0}, {30, 0}, {160, 0.2f}, {255, 0.6f}};
  return *t;
}

Image8 single_process(const BrickedVolume& v, const Camera& c, const RenderSettings& s) {
  Renderer r(v);
  ImageRGBA img;
  RA_CHECK(r.render(c, tf(), s, img).ok());
  return to_rgb8(img, {0, 0, 0});
}

TEST(ClusterFrame, MatchesTheSingleProcessRender) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  RenderSettings s;
  s.width = 96;
  s.height = 72;
  s.ert = 1;
  s.threads = 1;
  for (int workers : {1, 2, 3, 7}) {
    Cluster cluster(b, workers, 1);
    for (const Camera& c : cameras(volume_box(v->dims, v->spacing), 20)) {
      Image8 want = single_process(b, c, s);
      Image8 got = cluster.frame(c, tf(), s, 0.8);
      ASSERT_LE(max_channel_difference(want, got), 1) << workers << " workers";
    }
  }
}

TEST(ClusterFrame, ReplicationAndThresholdChangeNothingInThePicture) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  RenderSettings s;
  s.width = 80;
  s.height = 60;
  s.threads = 1;
  Cluster r1(b, 3, 1), r3(b, 3, 3), moving(b, 3, 1);
  for (const Camera& c : cameras(volume_box(v->dims, v->spacing), 12)) {
    Image8 a = r1.frame(c, tf(), s, 0.8), d = r3.frame(c, tf(), s, 0.8);
    Image8 m = moving.frame(c, tf(), s, 0.95);
    EXPECT_LE(max_channel_difference(a, d), 1);
    EXPECT_LE(max_channel_difference(a, m), 1);
  }
  EXPECT_GT(moving.transfers, 0);  // at threshold 0.95 the planner moves bricks
}

TEST(ClusterFrame, ModesAndDynamicResolution) {
  auto v = make_synthetic("blobs:48");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 12);
  Cluster cluster(b, 3, 2);
  for (Mode mode : {Mode::composite, Mode::mip})
    for (int level : {0, 2}) {
      RenderSettings s;
      s.width = 64;
      s.height = 48;
      s.mode = mode;
      s.resolution_level = level;
      s.threads = 1;
      Camera c = orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 1.8f);
      ASSERT_LE(max_channel_difference(single_process(b, c, s), cluster.frame(c, tf(), s, 0.8)), 1)
          << (mode == Mode::mip ? "mip" : "composite") << " level " << level;
    }
}

// The image partition across workers (the dataset on every one): each traces its band's rays
// across all bricks and finishes them, and the assembled frame is the single process's image
// partition, early termination and all: byte for byte from bands in 8 bits, within 1 from bands
// in half precision (a frame summed from passes).
TEST(ClusterFrame, ImageFramesMatchTheSingleProcessImagePartition) {
  auto v = make_synthetic("blobs:64");
  ASSERT_TRUE(v.ok());
  BrickedVolume b(*v, 16);
  const std::vector<Camera> views = cameras(volume_box(v->dims, v->spacing), 8);
  for (int workers : {1, 2, 3, 7}) {
    Renderer coordinator(b);
    std::vector<std::unique_ptr<Renderer>> renderers;
    for (int w = 0; w < workers; ++w) renderers.push_back(std::make_unique<Renderer>(b));
    BrickHistory history;
    for (Mode mode : {Mode::composite, Mode::mip})
      for (int level : {0, 2})
        for (const Camera& c : views) {
          RenderSettings s;
          s.width = 96, s.height = 72;
          s.mode = mode;
          s.resolution_level = level;
          s.partition = Partition::image_tiled;
          s.threads = 1;
          auto fp = coordinator.footprints(c, tf(), s);
          ASSERT_TRUE(fp.ok());
          FramePlan plan = plan_image_frame(*fp, {0, 0, s.width, s.height}, history, workers);
          ImageRGBA image;
          image.resize(s.width, s.height);
          Image8 bands{s.width, s.height, std::vector<uint8_t>(size_t(s.width) * s.height * 3)};
          std::fill(history.cost.begin(), history.cost.end(), 0);
          for (int w = 0; w < workers; ++w) {
            RenderSettings mine = s;
            mine.window = plan.regions[w];
            if (mine.window.empty()) continue;
            ImageRGBA region;
            auto st = renderers[w]->render_window(c, tf(), mine, region);
            ASSERT_TRUE(st.ok()) << st.message();
            for (int brick : plan.projects[w]) history.cost[brick] += st->brick_cost_ns[brick];
            decode_region_into(encode_region(region, Mode::composite), plan.regions[w],
                               Mode::composite, image);
            rgb8_into(reinterpret_cast<const uint8_t*>(band_rgb8(region).data()), plan.regions[w],
                      bands);
          }
          const Image8 one = single_process(b, c, s);
          ASSERT_EQ(max_channel_difference(one, bands), 0)
              << workers << " workers, mode " << int(mode) << " level " << level;
          ASSERT_LE(max_channel_difference(one, to_rgb8(image, {0, 0, 0})), 1)
              << workers << " workers, mode " << int(mode) << " level " << level;
        }
  }
}

// Run costs of one frame size as another's: each new run takes the old runs' costs over its
// fraction of the height, scaled by the pixels; a run over one not measured is not measured.
TEST(ClusterFrame, RunCostsResampleToAnotherSize) {
  // 96 rows in 6 runs at width 10, to 192 rows in 12 at width 20: each old run in two new ones,
  // with half its cost, four times the pixels.
  std::vector<double> out = resample_runs({6, 6, 6, 6, 6, 30}, {10, 96}, {20, 192});
  EXPECT_EQ(out, (std::vector<double>{12, 12, 12, 12, 12, 12, 12, 12, 12, 12, 60, 60}));
  out = resample_runs({6, 6, 0, 6, 6, 30}, {10, 96}, {20, 192});
  EXPECT_EQ(out[3], 12);
  EXPECT_EQ(out[4], 0);
  EXPECT_EQ(out[5], 0);
  EXPECT_EQ(out[6], 12);
  // Smaller, with a last run of 4 rows: the cost is kept, in proportion to the pixels.
  const std::vector<double> runs = {100, 100, 100, 75, 75, 75, 75};
  out = resample_runs(runs, {100, 100}, {100, 50});
  ASSERT_EQ(out.size(), 4u);
  EXPECT_NEAR(std::accumulate(out.begin(), out.end(), 0.0), 0.5 * 600, 1e-9);
  EXPECT_NEAR(out[0], 0.5 * (100 + 100), 1e-9);  // new rows 0..16: old rows 0..32
  // Nothing to resample: no frame before, or too few runs for its height.
  EXPECT_TRUE(resample_runs(runs, {0, 0}, {100, 50}).empty());
  EXPECT_TRUE(resample_runs({1, 2}, {100, 100}, {100, 50}).empty());
}

// A worker's tile bytes: its bricks' footprints within the area, and the parts of the others'
// footprints in its composition region; strips that keep every worker within a bound.
TEST(ClusterFrame, TileBytesCountTilesAndPiecesAndStripsKeepThemWithinABound) {
  Renderer::Footprints fp;
  fp.rect = {{0, 0, 100, 100}, {0, 0, 100, 50}, {0, 60, 10, 70}};
  FramePlan plan;
  plan.projects = {{0}, {1, 2}};  // two workers: regions rows 0..50 and 50..100
  const int64_t px = sizeof(Rgba);
  const PixelRect all{0, 0, 100, 100};
  // Worker 0: brick 0 (100x100), and of worker 1's bricks the parts in rows 0..50 (brick 1).
  // Worker 1: bricks 1 and 2 (5000 + 100), and brick 0's rows 50..100.
  EXPECT_EQ(tile_bytes(fp, plan, all), (std::vector<int64_t>{(10000 + 5000) * px, (5100 + 5000) * px}));
  // Within a strip (regions rows 50..75 and 75..100), only what falls in it: worker 0 brick 0's
  // half and brick 2 in its region; worker 1 brick 2 and brick 0's rows 75..100.
  EXPECT_EQ(tile_bytes(fp, plan, {0, 50, 100, 100}),
            (std::vector<int64_t>{(5000 + 100) * px, (100 + 2500) * px}));
  EXPECT_EQ(tile_strips(fp, plan, all, 15000 * px), 1);
  EXPECT_EQ(tile_strips(fp, plan, all, 0), 1);  // no bound
  for (int64_t bound : {12000 * px, 4000 * px, 700 * px}) {
    const int n = tile_strips(fp, plan, all, bound);
    EXPECT_GT(n, 1) << bound;
    for (const PixelRect& strip : composition_regions(all, n))
      for (int64_t b : tile_bytes(fp, plan, strip)) EXPECT_LE(b, bound) << n;
  }
  // A bound not even kMaxTileStrips strips meet: none.
  EXPECT_EQ(tile_strips(fp, plan, all, px), 0);
  EXPECT_EQ(tile_strips(fp, plan, {0, 0, 100, 3}, 250 * px), 3);  // a strip a row
}

// The bands cover the area in order, cut at multiples of kBandRows rows where the estimated cost
// reaches equal shares, each at least a run of them while they last; each worker loads the
// bricks that meet its band. The image partition needs every full-resolution brick on every
// worker.
TEST(ClusterFrame, ImageBandsBalanceTheEstimatedCost) {
  Renderer::Footprints fp;
  // Brick 0: costly, over the top 40 rows; bricks 1..3 cheap, below it.
  fp.rect = {{0, 0, 100, 40}, {0, 40, 100, 60}, {0, 60, 100, 80}, {0, 80, 100, 100}};
  fp.front_to_back = {0, 1, 2, 3};
  fp.level = {0, 0, 0, 0};
  BrickHistory history = measured({9000, 1000, 1000, 1000});
  FramePlan plan = plan_image_frame(fp, {0, 0, 100, 100}, history, 2);
  EXPECT_EQ(plan.partition, Partition::image_tiled);
  ASSERT_EQ(plan.regions.size(), 2u);
  // Half of 12000: rows 0..16 hold 3600, 16..32 as much, and 32..48 2200 (its middle at 8300).
  EXPECT_EQ(plan.regions[0], (PixelRect{0, 0, 100, 32}));
  EXPECT_EQ(plan.regions[1], (PixelRect{0, 32, 100, 100}));
  EXPECT_EQ(plan.projects[0], (std::vector<int>{0}));
  EXPECT_EQ(plan.projects[1], (std::vector<int>{0, 1, 2, 3}));
  EXPECT_NEAR(plan.assignment.estimated_balance, 6000.0 / 7200, 1e-9);
  EXPECT_TRUE(plan.assignment.transfers.empty());
  // Measured runs, where every run of the area has one, cut the bands instead: the top 48 rows
  // (3 runs of 16) took as long as the 52 below.
  BrickHistory timed = history;
  timed.run_cost = {100, 100, 100, 75, 75, 75, 75};
  FramePlan by_runs = plan_image_frame(fp, {0, 0, 100, 100}, timed, 2);
  EXPECT_EQ(by_runs.regions[0], (PixelRect{0, 0, 100, 48}));
  EXPECT_NEAR(by_runs.assignment.estimated_balance, 1, 1e-9);
  timed.run_cost[6] = 0;  // one not measured: the bricks' estimates
  EXPECT_EQ(plan_image_frame(fp, {0, 0, 100, 100}, timed, 2).regions[0], plan.regions[0]);
  // Measured at another size of the same view (moving frames, then the still one): the runs
  // resampled cut the bands where they cut before, in proportion.
  BrickHistory taller = timed;
  taller.run_cost = {100, 100, 100, 75, 75, 75, 75};
  taller.run_cost = resample_runs(taller.run_cost, {100, 100}, {100, 200});
  Renderer::Footprints tall = fp;
  for (PixelRect& r : tall.rect) r.y0 *= 2, r.y1 *= 2;
  FramePlan after_stop = plan_image_frame(tall, {0, 0, 100, 200}, taller, 2);
  EXPECT_EQ(after_stop.regions[0], (PixelRect{0, 0, 100, 96}));
  EXPECT_NEAR(after_stop.assignment.estimated_balance, 1, 1e-9);
  // Bricks that meet only the rays just past a band, which a reduced frame upsamples from, are
  // the band's to load too.
  Renderer::Footprints two;
  two.rect = {{0, 0, 100, 16}, {0, 16, 100, 32}};
  two.front_to_back = {0, 1};
  two.level = {0, 0};
  BrickHistory even = measured({1000, 1000});
  FramePlan halves = plan_image_frame(two, {0, 0, 100, 32}, even, 2);
  EXPECT_EQ(halves.regions[0], (PixelRect{0, 0, 100, 16}));
  EXPECT_EQ(halves.projects[0], (std::vector<int>{0, 1}));
  EXPECT_EQ(halves.projects[1], (std::vector<int>{0, 1}));
  // A strip of a frame in strips (rows 50..100): cuts still at multiples of 16 from the top.
  plan = plan_image_frame(fp, {0, 50, 100, 100}, history, 3);
  for (int w = 0; w < 3; ++w) {
    EXPECT_FALSE(plan.regions[w].empty()) << w;
    if (w > 0) {
      EXPECT_EQ(plan.regions[w].y0 % kBandRows, 0) << w;
    }
  }
  EXPECT_EQ(plan.regions[0].y0, 50);
  EXPECT_EQ(plan.regions[2].y1, 100);
  // Three workers over three rows: one band, the others empty.
  fp.rect = {{0, 0, 100, 1}};
  fp.front_to_back = {0};
  fp.level = {0};
  history = measured({5000});
  plan = plan_image_frame(fp, {0, 0, 100, 3}, history, 3);
  EXPECT_EQ(plan.regions[0], (PixelRect{0, 0, 100, 3}));
  for (int w = 1; w < 3; ++w) EXPECT_TRUE(plan.regions[w].empty()) << w;
  // Replicated: every brick with a footprint on every worker, except those of coarser levels.
  Holdings h = *initial_placement(4, 2, 1.0);
  fp.rect = {{0, 0, 9, 9}, {}, {0, 0, 9, 9}, {}};
  fp.front_to_back = {0, 2};
  fp.level = {0, 0, 0, 0};
  EXPECT_FALSE(replicated(fp, h));
  for (int b : {0, 2}) h.held[0][b] = h.held[1][b] = 1;
  EXPECT_TRUE(replicated(fp, h));
  h.held[1][2] = 0;
  EXPECT_FALSE(replicated(fp, h));
  fp.level[2] = 1;
  EXPECT_TRUE(replicated(fp, h));
}

// Half precision keeps 500 stacked faint tiles free of banding.
TEST(ClusterFrame, HalfPrecisionTilesDoNotBand) {
  BrickTile t;
  t.brick = 0;
  t.rect = {0, 0, 256, 1};
  for (int x = 0; x < 256; ++x) {
    float v = 0.002f * float(x) / 255;
    t.pixels.push_back({v, 0, 0, v});
  }
  std::vector<PixelRect> one{{0, 0, 256, 1}};
  BrickTile back = decode_piece(split_tile(t, one, Mode::composite)[0], Mode::composite);
  ImageRGBA exact, half;
  exact.resize(256, 1);
  half.resize(256, 1);
  std::vector<const BrickTile*> exact_stack(500, &t), half_stack(500, &back);
  // The decoded tile is trimmed (its first pixel is empty): composite over the same region.
  composite_tiles(exact_stack, {0, 0, 256, 1}, Mode::composite, exact, 1);
  composite_tiles(half_stack, {0, 0, 256, 1}, Mode::composite, half, 1);
  for (int x = 0; x < 256; ++x) ASSERT_NEAR(exact.at(x, 0).r, half.at(x, 0).r, 0.5f / 255);
}

}  // namespace
}  // namespace ra

namespace ra {
namespace {

// A worker that holds only some bricks, loaded from the dataset file, projects exactly the tiles
// a worker holding everything does.
TEST(ClusterFrame, WorkersLoadOnlyTheirBricks) {
  auto v = make_synthetic("blobs:48");
  ASSERT_TRUE(v.ok());
  auto path = (std::filesystem::temp_directory_path() / "ra_cluster_frame_test.raw").string();
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(v->bytes.data()), std::streamsize(v->bytes.size()));
  BrickedVolume memory(*v, 12);
  auto lazy = BrickedVolume::open_raw(path, v->dims, 8, v->spacing, 12);
  ASSERT_TRUE(lazy.ok()) << lazy.message();
  std::vector<int> mine;
  for (int b = 0; b < int(memory.bricks().size()); b += 3) {
    mine.push_back(b);
    ASSERT_TRUE((*lazy)->load(b).ok());
  }
  RenderSettings s;
  s.width = 64;
  s.height = 48;
  Camera c = orbit_camera(volume_box(v->dims, v->spacing), 25, 15, 1.5f);
  Renderer whole(memory), part(**lazy);
  std::vector<BrickTile> a, b;
  ASSERT_TRUE(whole.project(c, tf(), s, mine, a).ok());
  ASSERT_TRUE(part.project(c, tf(), s, mine, b).ok());
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].brick, b[i].brick);
    ASSERT_EQ(a[i].pixels.size(), b[i].pixels.size());
    EXPECT_EQ(0, std::memcmp(a[i].pixels.data(), b[i].pixels.data(),
                             a[i].pixels.size() * sizeof(Rgba)));
  }
  // A brick it does not hold is refused, and so is a whole frame.
  auto refused = part.project(c, tf(), s, {1}, b);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.message().find("not loaded"), std::string::npos);
  ImageRGBA img;
  EXPECT_FALSE(part.render(c, tf(), s, img).ok());
}

// A brick's last cost predicts this frame's at this frame's level (half the samples a level);
// bricks never measured (newly in view) are estimated from their footprints at the time per pixel
// of the bricks measured, so the two kinds of estimate are in the same unit.
TEST(ClusterFrame, CostEstimatesFollowLevelsAndMeasuredTimePerPixel) {
  auto v = make_synthetic("blobs:128");
  ASSERT_TRUE(v.ok());
  BrickedVolume volume(*v, 32, 3);
  Renderer r(volume);
  RenderSettings s;
  s.width = 96;
  s.height = 72;
  s.multiresolution = true;
  auto fp = r.footprints(orbit_camera(volume_box(v->dims, v->spacing), 30, 20, 6), tf(), s);
  ASSERT_TRUE(fp.ok());
  std::vector<double> cost(volume.bricks().size(), 0);
  double predicted = 0, predicted_area = 0, unmeasured_area = 0;
  int coarse = 0;
  for (size_t i = 0; i < fp->front_to_back.size(); ++i) {
    int b = fp->front_to_back[i];
    double area = double(fp->rect[b].width()) * fp->rect[b].height();
    coarse += fp->level[b] > 0;
    if (i % 2 == 0 && area > 0) {
      cost[b] = full_resolution_cost(1000 * area * double(1 + i % 3), fp->level[b]);
      predicted += 1000 * area * double(1 + i % 3), predicted_area += area;
    } else {
      unmeasured_area += area;
    }
  }
  ASSERT_GT(coarse, 0) << "the far view samples no coarser level";
  Holdings h = *initial_placement(int(volume.bricks().size()), 2, 1.0);
  BrickHistory history = measured(cost);
  FramePlan plan = plan_frame(*fp, {0, 0, s.width, s.height}, history, h, 0.5);
  EXPECT_EQ(plan.level, fp->level);
  double work = plan.assignment.work[0] + plan.assignment.work[1];
  EXPECT_NEAR(work, predicted + unmeasured_area * predicted / predicted_area, 1e-6 * work);
  // The same view again: each coarse brick stays with the worker that has read it.
  FramePlan again = plan_frame(*fp, {0, 0, s.width, s.height}, history, h, 0.5);
  for (int b : fp->front_to_back)
    if (fp->level[b] > 0) {
      EXPECT_EQ(again.assignment.worker[b], plan.assignment.worker[b]) << b;
    }
}

}  // namespace
}  // namespace ra
