"""Dynamic resolution (thesis Fig. 2.7) as a ladder: rungs from full resolution down (the core's
resolution levels, then smaller images), the cost of each rung learnt as frames come back, and
the choice of the best rung whose predicted time fits a frame budget. Pure logic: the caller
gives the time and the learnt costs.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

# (image scale, core resolution level): best first, each casting fewer rays than the one before.
RUNGS = ((1.0, 0), (1.0, 1), (1.0, 2), (1.0, 3), (0.5, 2), (0.5, 3), (0.25, 3))
EXPLORE_EVERY_S = 1.0  # at most this often, a guessed rung is tried to learn its cost
LEARNING_RATE = 0.3    # a new measurement's weight in a rung's cost


def unknown_costs() -> list[float]:
    """Render times in ms per rung, 0 while not known."""
    return [0.0] * len(RUNGS)


class Ladder:
    def __init__(self, ray_share: Sequence[float]):
        """`ray_share[level]`: the share of a full frame's rays cast at a core resolution level
        (CoreDefaults.ray_share)."""
        self.ray_share = ray_share
        self.explored_at = -math.inf

    def work(self, rung: int) -> float:
        scale, level = RUNGS[rung]
        return scale * scale * self.ray_share[level]

    def predicted_ms(self, costs: Sequence[float], rung: int) -> float:
        if costs[rung]:
            return costs[rung]
        known = [(r, c) for r, c in enumerate(costs) if c]
        if not known:
            return math.inf  # nothing known: start at the cheapest rung and learn from there
        # Between two learnt rungs: linear in the rays cast (a frame has a fixed cost too).
        # Beyond them: as the nearest, taking half its cost as fixed and half as the rays'.
        w = self.work(rung)
        above = [(self.work(r), c) for r, c in known if self.work(r) > w]
        below = [(self.work(r), c) for r, c in known if self.work(r) < w]
        if above and below:
            (w0, c0), (w1, c1) = max(below), min(above)
            return c0 + (c1 - c0) * (w - w0) / (w1 - w0)
        w0, c0 = min(above) if above else max(below)
        return c0 * (0.5 + 0.5 * w / w0)

    def choose(self, costs: Sequence[float], budget_ms: float, now: float) -> int:
        """The best rung predicted to fit the budget; `now` in seconds, on any steady clock."""
        best = next((r for r in range(len(RUNGS)) if self.predicted_ms(costs, r) <= budget_ms),
                    len(RUNGS) - 1)
        # Costs beyond the learnt rungs are guesses: now and then, try the next better rung once,
        # if the guess is within twice the budget, to learn its cost.
        if (best > 0 and not costs[best - 1] and self.predicted_ms(costs, best - 1) <= 2 * budget_ms
                and now - self.explored_at > EXPLORE_EVERY_S):
            self.explored_at = now
            return best - 1
        return best

    @staticmethod
    def learn(costs: list[float], rung: int, ms: float) -> None:
        c = costs[rung]
        costs[rung] = ms if not c else (1 - LEARNING_RATE) * c + LEARNING_RATE * ms
