"""Dynamic resolution (thesis Fig. 2.7) as a ladder: rungs from the still frame's down, what each
costs, and one session's choice of the best-looking rung whose predicted time fits its frame
budget.

- A rung is an image scale, a core resolution level and a sample step (a multiple of the scene's;
  the core corrects opacity for the step, so the picture keeps its brightness). Rungs are in the
  order of the footprint PSNR they measured against the still frame on the MRIs and the CT of
  ../shared/data (issue 18; where the datasets disagree, most of them): for the same samples, a
  smaller image or a step up to 2 loses less than the core's band levels, whose blocks show on
  screen, or a step of 3, so every rung is at level 0 for now.
- `RungCosts` is what one kind of frame costs, shared by the sessions that render it: each
  rung's measured time, and a model fitted over them that predicts the rungs not measured
  recently, so after a few frames every rung has a cost.
- `RungCosts` also keeps what each rung looks like, as the sessions learn it when the user stops
  (quality.py): a rung measured to look no better than a cheaper one is passed over, since the
  order above is the MRIs' and the CT's, and a dataset may disagree.
- `Ladder` is one session's choice: it steps down as soon as its rung is slow, steps up only
  with a margin (noise around a boundary must not flip it every frame), and now and then probes
  the rung above, when frames come at twice the target rate or that rung's cost is a guess.

Pure logic: the caller gives the time (seconds on any steady clock) and the measurements.
"""
from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np


@dataclass(frozen=True)
class Rung:
    scale: float  # of the viewport's width and height
    level: int    # the core's resolution level
    step: float   # times the scene's sample step


RUNGS = (Rung(1.0, 0, 1.0), Rung(1.0, 0, 1.5),
         Rung(0.75, 0, 1.0), Rung(0.75, 0, 1.5), Rung(0.75, 0, 2.0),
         Rung(0.5, 0, 1.0), Rung(0.5, 0, 1.5), Rung(0.5, 0, 2.0),
         Rung(0.375, 0, 1.0), Rung(0.375, 0, 2.0),
         Rung(0.25, 0, 1.0), Rung(0.25, 0, 2.0), Rung(0.1875, 0, 2.0), Rung(0.125, 0, 2.0))
CHEAPEST = len(RUNGS) - 1

FRESH_S = 2.0         # a rung measured within this long is judged by its measurement
# A rung's measurement is the median of its last frames: on a shared machine one frame in ten
# or so takes several times its usual time (issue 18's runs), and one such frame must not move
# the ladder.
MEDIAN_OF = 3
HALF_LIFE_S = 2.0     # of a measurement's weight in the model, behind the newest one
OVERHEAD_FRAMES = 16  # the overhead is the least of these frames': queueing only adds to it
MAX_MS = 1e6          # a frame times out long before: beyond this a measurement is broken
# The model's terms: a fixed cost per frame, a cost per pixel (today's cluster spends most of a
# reduced frame on its pixels: issue 18) and a cost per sample taken (rays over the step), each
# in milliseconds for a full frame's worth. With fewer than three rungs measured the fit is
# not determined: the ridge then puts the time in the work rather than in the fixed cost, which
# overestimates larger rungs (they are probed before they are taken) rather than underestimate
# them (a frame far over the budget).
RIDGE = np.array([1e-2, 1e-6, 1e-6])
TERMS = [list(t) for n in (3, 2, 1) for t in combinations(range(3), n)]

UP_MARGIN = 0.85  # a better rung is taken when predicted within this share of the budget
QUALITY_WEIGHT = 0.5  # of a rung's newest PSNR against what it measured before
PROBE_REACH = 1.5  # a guessed rung above is probed when predicted within this many budgets
PROBE_EVERY_S = 1.0  # at most this often, per session


class RungCosts:
    """What one kind of frame costs (a dataset, a viewport, the scene's settings): bounded, the
    last MEDIAN_OF frames' times per rung and the overheads of the last OVERHEAD_FRAMES frames."""

    def __init__(self, ray_share: Sequence[float]):
        """`ray_share[level]`: the share of a full frame's rays cast at a core resolution level
        (CoreDefaults.ray_share)."""
        self.features = np.array([[1.0, r.scale ** 2, r.scale ** 2 * ray_share[r.level] / r.step]
                                  for r in RUNGS])
        self.recent: list[deque[float]] = [deque(maxlen=MEDIAN_OF) for _ in RUNGS]
        self.ms = [math.nan] * len(RUNGS)  # measured, nan until a frame of the rung comes back
        self.at = [-math.inf] * len(RUNGS)
        self.overheads: deque[float] = deque(maxlen=OVERHEAD_FRAMES)
        self.quality_db = [math.nan] * len(RUNGS)  # footprint PSNR against the still frame
        self._model: np.ndarray | None = None
        self._fitted = True  # the model is of the measurements as they are

    def learn(self, rung: int, ms: float, overhead_ms: float, now: float) -> None:
        """A frame of `rung` took `ms` of render time; the round trip's rest was `overhead_ms`."""
        if not 0 <= ms <= MAX_MS:
            return  # a broken measurement teaches nothing
        recent = self.recent[rung]
        if not self.fresh(rung, now):
            recent.clear()  # what it cost then says less than the model of what it costs now
        recent.append(ms)
        self.ms[rung], self.at[rung] = statistics.median(recent), now
        if math.isfinite(overhead_ms):
            self.overheads.append(max(0.0, overhead_ms))
        self._fitted = False

    def learn_quality(self, rung: int, db: float) -> None:
        """A frame of `rung` measured `db` against the still frame of its camera."""
        if not 0 <= rung < len(RUNGS) or not math.isfinite(db):
            return
        old = self.quality_db[rung]
        self.quality_db[rung] = db if math.isnan(old) else old + QUALITY_WEIGHT * (db - old)

    def dominated(self, rung: int) -> bool:
        """Whether a cheaper rung is measured to look at least as good as this one."""
        q = self.quality_db[rung]
        return not math.isnan(q) and any(c >= q for c in self.quality_db[rung + 1:])

    def fresh(self, rung: int, now: float) -> bool:
        return now - self.at[rung] < FRESH_S

    @property
    def overhead_ms(self) -> float:
        return min(self.overheads, default=0.0)

    def measured(self) -> list[float]:
        """The measured time of each rung measured so far."""
        return [ms for ms in self.ms if not math.isnan(ms)]

    def predicted(self, now: float) -> list[float]:
        """Each rung's time: measured if fresh, else from the model; inf while nothing is known."""
        c = self.model()
        return [self.ms[r] if self.fresh(r, now) else
                math.inf if c is None else float(self.features[r] @ c) for r in range(len(RUNGS))]

    def model(self) -> np.ndarray | None:
        """The terms' coefficients: least squares over the measured rungs, each weighted by how
        recent its measurement is, no coefficient negative. None before any measurement."""
        if not self._fitted:
            self._model, self._fitted = self._fit(), True
        return self._model

    def _fit(self) -> np.ndarray | None:
        rows = [r for r, ms in enumerate(self.ms) if not math.isnan(ms)]
        if not rows:
            return None
        newest = max(self.at)
        x, y = self.features[rows], np.array([self.ms[r] for r in rows])
        # Each rung counts by its error as a share of its time (a frame's time varies by a share
        # of it), the more recent the more.
        w = np.array([0.5 ** ((newest - self.at[r]) / HALF_LIFE_S) for r in rows])
        w /= np.maximum(y, 1.0) ** 2
        w /= w.max()
        return _nonnegative_least_squares(x, y, w)


def _nonnegative_least_squares(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The coefficients minimising the weighted squared error plus the ridge, none negative: for
    three terms, the best of the fits over each subset of terms that come out non-negative."""
    best, best_error = np.zeros(3), math.inf
    for terms in TERMS:
        xt, ridge = x[:, terms], RIDGE[terms]
        c = np.linalg.solve(xt.T @ (w[:, None] * xt) + np.diag(ridge), xt.T @ (w * y))
        if (c < 0).any():
            continue
        error = float(w @ (y - xt @ c) ** 2 + ridge @ c ** 2)
        if error < best_error:
            best, best_error = np.zeros(3), error
            best[terms] = c
    return best


class Ladder:
    """One session's rung, chosen frame by frame."""

    def __init__(self):
        self.rung: int | None = None  # the last choice
        self.probed_at = -math.inf

    def choose(self, costs: RungCosts, interval_ms: float, now: float) -> int:
        """The rung of the next moving frame, for a frame every `interval_ms`; the render time's
        budget is that less the overhead every frame pays outside the cluster."""
        budget = interval_ms - costs.overhead_ms
        predicted = costs.predicted(now)
        current = self.rung
        taken = [not costs.dominated(r) for r in range(len(RUNGS))]  # the cheapest always is
        if current is None or predicted[current] > budget or not taken[current]:
            # Too slow, passed over (or the first frame): down to the best rung that fits, the
            # cheapest if none.
            start = 0 if current is None else current + 1
            choice = next((r for r in range(start, CHEAPEST) if taken[r] and predicted[r] <= budget),
                          CHEAPEST)
        else:
            choice = next((r for r in range(current)
                           if taken[r] and predicted[r] <= UP_MARGIN * budget), current)
        # Neighbouring rungs differ by at most 2.25 times in pixels and in samples, so the rung
        # above one whose frames come at twice the target rate costs about the budget at most,
        # whatever the model guesses.
        above = next((r for r in range(choice - 1, -1, -1) if taken[r]), -1)
        at_twice_the_rate = (costs.fresh(choice, now) and
                             predicted[choice] + costs.overhead_ms <= interval_ms / 2)
        if (above >= 0 and not costs.fresh(above, now) and now - self.probed_at >= PROBE_EVERY_S
                and (at_twice_the_rate or predicted[above] <= PROBE_REACH * budget)):
            self.probed_at = now
            choice = above
        self.rung = choice
        return choice
