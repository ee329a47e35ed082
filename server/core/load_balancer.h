// The cluster's load balancer (thesis §6.2), as a pure function: estimated brick costs, which
// worker holds which brick, which workers composite each brick's tile, and a load-balance
// threshold in; the assignment of bricks to workers, the brick transfers it needs and the cache
// evictions that make room out. No sockets and no clocks, so it is tested and replayed offline.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "status.h"

namespace ra {

// Which worker holds which brick. There is no master copy: any copy serves (§6.2).
struct Holdings {
  int workers = 0;
  int slots = 0;    // cache slots per worker
  int transit = 0;  // bricks a worker may send or receive in one frame; 0: no limit
  std::vector<std::vector<uint8_t>> held;  // held[w][b]

  int bricks() const { return held.empty() ? 0 : int(held[0].size()); }
  int copies(int brick) const;
  int used(int worker) const;
};

// Brick cache slots a worker's memory budget gives: three quarters of it hold bricks, the rest is
// the frame's working memory: bricks in transit (an eighth), the object partition's tiles (an
// eighth).
inline int64_t brick_slots(int64_t budget_bytes, int64_t brick_bytes) {
  return budget_bytes / 4 * 3 / brick_bytes;
}

// Bricks a worker may have in transit in one frame, sent and received together: half of the
// working memory that brick_slots leaves, so moving bricks never takes a worker past its budget.
inline int64_t transit_slots(int64_t budget_bytes, int64_t brick_bytes) {
  return std::max<int64_t>(1, budget_bytes / 8 / brick_bytes);
}

// What the object partition's tiles (frame.h, tile_bytes) may take in a worker at once: the
// working memory that brick_slots and transit_slots leave.
inline int64_t tile_budget(int64_t budget_bytes) { return budget_bytes / 8; }

// Initial placement: round-robin, then with replication factor R > 1 the caches are filled with
// fairly assigned extra copies, R x B copies in all (slots per worker = ceil(R x B / N)).
Result<Holdings> initial_placement(int bricks, int workers, double replication);

struct BrickDemand {
  double cost = 0;                 // estimated cost (last frame's measured cost)
  std::vector<int> compositors;    // workers whose composition region the brick's tile overlaps
  // Sampled from a coarser level, which every worker reads from the brick store itself: any
  // worker may project it, and no brick moves for it. `reader` has read it already (-1: none):
  // it counts as the brick's holder, so the brick stays there while the balance allows.
  bool anywhere = false;
  int reader = -1;
};

struct Transfer {
  int brick, from, to;
};
struct Eviction {
  int worker, brick;
};

struct Assignment {
  std::vector<int> worker;  // per brick: the worker that projects it, -1 if it has no demand
  std::vector<Transfer> transfers;
  std::vector<Eviction> evictions;
  std::vector<double> work;        // estimated work per worker
  double estimated_balance = 1;    // mean / max of `work`
};

// The three-tier greedy algorithm of §6.2. For each brick in decreasing order of cost:
//  1. the least-loaded worker that holds it and composites its tile, if that stays under the work
//     threshold (mean work / threshold);
//  2. else the least-loaded other worker that holds it, if that stays under the threshold;
//  3. else the least-loaded worker (a holder among equals), which then receives the brick from a
//     holder chosen fairly (the one that has sent the fewest bricks this frame), evicting a brick
//     it is not projecting of which another copy remains; where every brick it holds is a last
//     copy (replication 1), it swaps one of them with the sender instead. Once the receiver or
//     every holder has spent the frame's transit slots, the brick stays with its least-loaded
//     holder: the costliest bricks move first, and the rest wait for the next frames.
// Bricks with zero cost and no compositor are not assigned. `holdings` is updated in place with
// the transfers and evictions, so the next frame starts from the new caches. Workers carry out
// their transfers (send) before their evictions, so a brick may be sent and dropped in one frame.
Assignment balance_load(const std::vector<BrickDemand>& demand, Holdings& holdings,
                        double threshold);

}  // namespace ra
