#include "load_balancer.h"

#include <gtest/gtest.h>

#include <random>

namespace ra {
namespace {

TEST(LoadBalancer, InitialPlacementIsRoundRobinWithFairExtraCopies) {
  for (int workers : {1, 2, 3, 7})
    for (double r : {1.0, 1.5, 2.0, double(workers)}) {
      if (r > workers) continue;
      auto h = initial_placement(50, workers, r);
      ASSERT_TRUE(h.ok()) << h.message();
      int64_t total = 0;
      for (int b = 0; b < 50; ++b) {
        EXPECT_GE(h->copies(b), 1);
        EXPECT_TRUE(h->held[b % workers][b]);  // the first copy round-robin
        total += h->copies(b);
      }
      EXPECT_EQ(total, std::llround(r * 50)) << workers << " workers, R " << r;
      for (int w = 0; w < workers; ++w) EXPECT_LE(h->used(w), h->slots);
    }
  EXPECT_FALSE(initial_placement(10, 3, 4).ok());
  EXPECT_FALSE(initial_placement(10, 3, 0.5).ok());
  EXPECT_FALSE(initial_placement(10, 0, 1).ok());
}

// Two workers hold the brick; worker 0 also composites its tile.
Holdings two_holders() {
  Holdings h;
  h.workers = 3;
  h.slots = 3;
  h.held = {{1, 0, 0}, {1, 0, 0}, {0, 1, 1}};
  return h;
}

TEST(LoadBalancer, FirstChoiceHoldsTheBrickAndCompositesItsTile) {
  Holdings h = two_holders();
  std::vector<BrickDemand> d{{1, {0}}, {1, {2}}, {1, {2}}};
  Assignment a = balance_load(d, h, 0.5);
  EXPECT_EQ(a.worker[0], 0);
  EXPECT_TRUE(a.transfers.empty());
}

TEST(LoadBalancer, SecondChoiceIsAnotherHolderWhenTheFirstIsOverThreshold) {
  Holdings h = two_holders();
  // Brick 1 (held by worker 2 only) goes first and loads worker 2; brick 0's compositor is
  // worker 2 too, which is over the threshold, so brick 0 goes to a holder: worker 0 or 1.
  h.held = {{1, 0, 0}, {1, 0, 0}, {1, 1, 1}};
  std::vector<BrickDemand> d{{3, {2}}, {4, {2}}, {0, {}}};
  Assignment a = balance_load(d, h, 0.9);
  EXPECT_EQ(a.worker[1], 2);
  EXPECT_NE(a.worker[0], 2);
  EXPECT_TRUE(a.transfers.empty());
}

TEST(LoadBalancer, ThirdChoiceMovesTheBrickToTheLeastLoadedWorker) {
  Holdings h;
  h.workers = 2;
  h.slots = 4;
  h.held = {{1, 1, 1, 1}, {0, 0, 0, 0}};
  std::vector<BrickDemand> d(4, BrickDemand{1, {0}});
  Assignment a = balance_load(d, h, 0.9);
  // Worker 1 holds nothing: balance needs two bricks moved to it.
  EXPECT_EQ(a.transfers.size(), 2u);
  for (const Transfer& t : a.transfers) {
    EXPECT_EQ(t.from, 0);
    EXPECT_EQ(t.to, 1);
    EXPECT_EQ(a.worker[t.brick], 1);
  }
  EXPECT_NEAR(a.estimated_balance, 1, 1e-9);
  EXPECT_EQ(h.used(1), 2);
}

TEST(LoadBalancer, LowThresholdAvoidsMovingBricks) {
  Holdings h;
  h.workers = 2;
  h.slots = 4;
  h.held = {{1, 1, 1, 1}, {0, 0, 0, 0}};
  std::vector<BrickDemand> d(4, BrickDemand{1, {0}});
  // Threshold 0.5 allows all the work on one worker: nothing moves.
  Assignment a = balance_load(d, h, 0.5);
  EXPECT_TRUE(a.transfers.empty());
  EXPECT_NEAR(a.estimated_balance, 0.5, 1e-9);
}

TEST(LoadBalancer, ThresholdRespectedOnRandomFrames) {
  std::mt19937 rng(3);
  for (double threshold : {0.65, 0.8, 0.9, 0.95}) {
    auto h = initial_placement(200, 4, 1);
    ASSERT_TRUE(h.ok());
    for (int frame = 0; frame < 20; ++frame) {
      std::vector<BrickDemand> d(200);
      std::exponential_distribution<double> cost(1.0);
      for (int b = 0; b < 200; ++b) d[b] = {b < 100 + 5 * frame ? cost(rng) : 0, {b % 4}};
      Assignment a = balance_load(d, *h, threshold);
      // No worker passes the work threshold (mean / threshold) by more than one brick: only the
      // third tier exceeds it, and it picks the least-loaded worker.
      double total = 0, largest = 0;
      for (const auto& x : d) total += x.cost, largest = std::max(largest, x.cost);
      double mean = total / 4;
      for (double w : a.work) EXPECT_LE(w, mean / threshold + largest) << "threshold " << threshold;
      EXPECT_GE(a.estimated_balance, 0.8 * threshold);
    }
  }
}

TEST(LoadBalancer, NeverEvictsTheLastCopy) {
  std::mt19937 rng(11);
  for (double r : {1.0, 1.5, 3.0}) {
    auto h = initial_placement(60, 3, r);
    ASSERT_TRUE(h.ok());
    for (int frame = 0; frame < 50; ++frame) {
      // Load concentrated on a moving window of bricks, as typicalview does.
      std::vector<BrickDemand> d(60);
      std::uniform_real_distribution<double> u(0.5, 2);
      for (int b = 0; b < 60; ++b)
        d[b] = {std::abs(b - frame % 60) < 10 ? u(rng) : 0, {int(rng() % 3)}};
      Assignment a = balance_load(d, *h, 0.95);
      for (int b = 0; b < 60; ++b) ASSERT_GE(h->copies(b), 1) << "brick " << b;
      for (int w = 0; w < 3; ++w) ASSERT_LE(h->used(w), h->slots);
      for (int b = 0; b < 60; ++b)
        if (a.worker[b] >= 0) {
          ASSERT_TRUE(h->held[a.worker[b]][b]);
        }
    }
  }
}

TEST(LoadBalancer, SendersAreChosenFairly) {
  Holdings h;
  h.workers = 4;
  h.slots = 40;
  h.held.assign(4, std::vector<uint8_t>(20, 0));
  for (int b = 0; b < 20; ++b) h.held[0][b] = h.held[1][b] = 1;  // two holders of everything
  std::vector<BrickDemand> d(20, BrickDemand{1, {0}});
  Assignment a = balance_load(d, h, 0.95);
  int from0 = 0, from1 = 0;
  for (const Transfer& t : a.transfers) (t.from == 0 ? from0 : from1)++;
  EXPECT_EQ(from0 + from1, 10);  // workers 2 and 3 get five bricks each
  EXPECT_LE(std::abs(from0 - from1), 1);
}

// A worker sends and receives at most `transit` bricks a frame; the costliest move first, the rest
// stay with their holders, and the next frames move more.
TEST(LoadBalancer, TransitSlotsCapTheBricksMovedInAFrame) {
  Holdings h;
  h.workers = 2;
  h.slots = 8;
  h.transit = 2;
  h.held = {{1, 1, 1, 1, 1, 1, 1, 1}, {0, 0, 0, 0, 0, 0, 0, 0}};
  std::vector<BrickDemand> d(8);
  for (int b = 0; b < 8; ++b) d[b] = {double(8 - b), {0}};  // brick 0 the costliest
  Assignment a = balance_load(d, h, 0.95);
  ASSERT_EQ(a.transfers.size(), 2u);
  EXPECT_EQ(a.transfers[0].brick, 2);  // bricks 0 and 1 fill worker 0 up to the limit first
  for (int b = 0; b < 8; ++b) EXPECT_TRUE(h.held[a.worker[b]][b]);
  EXPECT_LT(a.estimated_balance, 0.95);
  // Over frames of the same demand, the balance reaches the threshold.
  for (int frame = 0; frame < 4 && a.estimated_balance < 0.95; ++frame) a = balance_load(d, h, 0.95);
  EXPECT_GE(a.estimated_balance, 0.95 - 1e-9);
}

// With replication 1 and full caches every move is a swap, two bricks in transit on each side.
TEST(LoadBalancer, SwapsCountTwiceAgainstTransit) {
  std::mt19937 rng(5);
  for (int transit : {1, 2, 5}) {
    auto h = initial_placement(60, 3, 1.0);
    ASSERT_TRUE(h.ok());
    h->transit = transit;
    for (int frame = 0; frame < 30; ++frame) {
      std::vector<BrickDemand> d(60);
      std::uniform_real_distribution<double> u(0.5, 2);
      for (int b = 0; b < 60; ++b) d[b] = {std::abs(b - frame * 2 % 60) < 12 ? u(rng) : 0, {0}};
      Assignment a = balance_load(d, *h, 0.95);
      std::vector<int> moved(3, 0);
      for (const Transfer& t : a.transfers) ++moved[t.from], ++moved[t.to];
      for (int w = 0; w < 3; ++w) {
        ASSERT_LE(moved[w], transit) << "worker " << w << ", frame " << frame;
        ASSERT_LE(h->used(w), h->slots);
      }
      for (int b = 0; b < 60; ++b) {
        ASSERT_GE(h->copies(b), 1);
        if (a.worker[b] >= 0) {
          ASSERT_TRUE(h->held[a.worker[b]][b]);
        }
      }
    }
  }
}

// Bricks sampled from a coarse level go to whoever balances best and never move.
TEST(LoadBalancer, BricksAnyWorkerReadsNeverMove) {
  auto h = initial_placement(8, 2, 1.0);
  ASSERT_TRUE(h.ok());
  std::vector<BrickDemand> demand(8);
  for (int b = 0; b < 8; ++b) {
    demand[b].cost = b < 4 ? 10 : 1;
    demand[b].compositors = {0};  // all on worker 0's region: tier 1 would pile them there
    demand[b].anywhere = true;
  }
  Holdings before = *h;
  Assignment a = balance_load(demand, *h, 0.9);
  EXPECT_TRUE(a.transfers.empty());
  EXPECT_TRUE(a.evictions.empty());
  EXPECT_EQ(h->held, before.held);
  EXPECT_GE(a.estimated_balance, 0.9);
}

// A coarse brick stays with the worker that has read it while that keeps the balance, and goes
// to the least-loaded worker, without a transfer, when it does not.
TEST(LoadBalancer, BricksAnyWorkerReadsStayWithTheirReader) {
  auto h = initial_placement(4, 2, 1.0);
  ASSERT_TRUE(h.ok());
  std::vector<BrickDemand> demand(4);
  for (int b = 0; b < 4; ++b) {
    demand[b].cost = 1;
    demand[b].compositors = {0};
    demand[b].anywhere = true;
    demand[b].reader = 1;  // worker 1 read them all; worker 0 composites them
  }
  Assignment a = balance_load(demand, *h, 0.5);  // one worker may take all
  for (int b = 0; b < 4; ++b) EXPECT_EQ(a.worker[b], 1);
  a = balance_load(demand, *h, 0.9);  // two each
  EXPECT_NEAR(a.estimated_balance, 1, 1e-9);
  EXPECT_TRUE(a.transfers.empty());
}

}  // namespace
}  // namespace ra
