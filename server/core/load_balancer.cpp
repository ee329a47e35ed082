#include "load_balancer.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace ra {

int Holdings::copies(int brick) const {
  int n = 0;
  for (const auto& h : held) n += h[brick];
  return n;
}

int Holdings::used(int worker) const {
  return int(std::count(held[worker].begin(), held[worker].end(), uint8_t(1)));
}

Result<Holdings> initial_placement(int bricks, int workers, double replication) {
  if (workers < 1) return Status::error("a cluster needs at least one worker");
  if (bricks < 1) return Status::error("a volume has at least one brick");
  if (!(replication >= 1 && replication <= workers))
    return Status::error("replication factor must be between 1 and the number of workers (" +
                         std::to_string(workers) + ")");
  Holdings h;
  h.workers = workers;
  int64_t copies = std::llround(replication * bricks);
  h.slots = int((copies + workers - 1) / workers);
  h.held.assign(workers, std::vector<uint8_t>(bricks, 0));
  // Round-robin first copies spread neighbouring bricks, whose costs are correlated, over all
  // workers (§6.2).
  for (int b = 0; b < bricks; ++b) h.held[b % workers][b] = 1;
  // Extra copies: brick b's k-th copy goes k workers further on, so each worker gets a fair share
  // and never two copies of one brick.
  int64_t placed = bricks;
  for (int k = 1; k < workers && placed < copies; ++k)
    for (int b = 0; b < bricks && placed < copies; ++b) {
      int w = (b + k) % workers;
      if (h.used(w) >= h.slots) continue;
      h.held[w][b] = 1;
      ++placed;
    }
  return h;
}

Assignment balance_load(const std::vector<BrickDemand>& demand, Holdings& h, double threshold) {
  const int bricks = int(demand.size()), workers = h.workers;
  RA_CHECK(h.bricks() == bricks);
  RA_CHECK(threshold > 0 && threshold <= 1);
  Assignment out;
  out.worker.assign(bricks, -1);
  out.work.assign(workers, 0);

  std::vector<int> order;
  double total = 0;
  for (int b = 0; b < bricks; ++b)
    if (demand[b].cost > 0 || !demand[b].compositors.empty()) {
      order.push_back(b);
      total += demand[b].cost;
    }
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return demand[a].cost > demand[b].cost; });
  // The most work any worker may take while the estimated balance (mean / max) stays at or above
  // the threshold.
  const double limit = total / workers / threshold;

  auto least_loaded = [&](auto&& allowed) {
    int best = -1;
    for (int w = 0; w < workers; ++w)
      if (allowed(w) && (best < 0 || out.work[w] < out.work[best])) best = w;
    return best;
  };
  std::vector<int> sent(workers, 0), moved(workers, 0);  // moved: sent or received
  auto may_move = [&](int w, int n) { return h.transit == 0 || moved[w] + n <= h.transit; };
  auto move = [&](int brick, int from, int to) {
    out.transfers.push_back({brick, from, to});
    h.held[to][brick] = 1;
    ++moved[from], ++moved[to];
  };
  std::vector<std::vector<uint8_t>> projecting(workers, std::vector<uint8_t>(bricks, 0));
  for (int b : order) {
    const double cost = demand[b].cost;
    const auto& comp = demand[b].compositors;
    auto composites = [&](int w) { return std::find(comp.begin(), comp.end(), w) != comp.end(); };
    const bool anywhere = demand[b].anywhere;
    auto holds = [&](int w) { return anywhere ? w == demand[b].reader : h.held[w][b] != 0; };
    int first = least_loaded([&](int w) { return holds(w) && composites(w); });
    int chosen = -1;
    if (first >= 0 && out.work[first] + cost <= limit) {
      chosen = first;
    } else {
      int second = least_loaded([&](int w) { return holds(w) && w != first; });
      if (second >= 0 && out.work[second] + cost <= limit) {
        chosen = second;
      } else {
        // The least-loaded worker; among equals, one that holds the brick moves nothing.
        chosen = least_loaded([](int) { return true; });
        for (int w = 0; w < workers; ++w)
          if (holds(w) && out.work[w] == out.work[chosen]) chosen = w;
      }
    }
    if (!holds(chosen) && !anywhere) {
      RA_CHECK(h.copies(b) >= 1);  // at least one copy of every brick exists at all times
      // Fair choice of sender among the holders that may still send: the one that has sent the
      // fewest so far.
      int from = -1;
      for (int w = 0; w < workers; ++w)
        if (h.held[w][b] && may_move(w, 1) && (from < 0 || sent[w] < sent[from])) from = w;
      bool moves = from >= 0 && may_move(chosen, 1);
      if (moves && h.used(chosen) >= h.slots) {
        // Make room: a brick the receiver does not project this frame and that has another copy.
        // The cheapest goes first: it is the least likely to be wanted here again.
        int victim = -1;
        for (int v = 0; v < bricks; ++v)
          if (h.held[chosen][v] && !projecting[chosen][v] && h.copies(v) > 1 &&
              (victim < 0 || demand[v].cost < demand[victim].cost))
            victim = v;
        if (victim >= 0) {
          h.held[chosen][victim] = 0;
          out.evictions.push_back({chosen, victim});
        } else if (may_move(chosen, 2) && may_move(from, 2)) {
          // Every brick here is a last copy (replication 1 with full caches): swap one the
          // receiver does not project for this one, so both stay full and each brick keeps a copy.
          int swap = -1;
          for (int v = 0; v < bricks; ++v)
            if (h.held[chosen][v] && !projecting[chosen][v] && !h.held[from][v] &&
                (swap < 0 || demand[v].cost < demand[swap].cost))
              swap = v;
          if (swap >= 0) {
            move(swap, chosen, from);
            h.held[chosen][swap] = 0;
            h.held[from][b] = 0;
            out.evictions.push_back({chosen, swap});
            out.evictions.push_back({from, b});
          }
          moves = swap >= 0;
        } else {
          moves = false;
        }
      }
      if (moves) {
        move(b, from, chosen);
        ++sent[from];
      } else {
        // Nothing may go, or no more this frame: the brick stays with a holder.
        chosen = least_loaded([&](int w) { return h.held[w][b] != 0; });
      }
    }
    out.worker[b] = chosen;
    projecting[chosen][b] = 1;
    out.work[chosen] += cost;
  }
  double mx = *std::max_element(out.work.begin(), out.work.end());
  out.estimated_balance = mx > 0 ? total / workers / mx : 1;
  return out;
}

}  // namespace ra
