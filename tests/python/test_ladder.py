"""The resolution ladder's choice as pure logic, with synthetic costs: a rung that fits is taken,
rungs not tried are predicted, a slow rung steps down at once, frames at twice the target rate
try the rung above, noise at a boundary does not flip the choice, the state stays bounded; and
what the planner asks the cluster for at a rung."""
from __future__ import annotations

import math
import random
import statistics
from collections import Counter
import sys
from types import SimpleNamespace

import pytest

from gateway_harness import ROOT

sys.path.insert(0, str(ROOT / "server"))
from gateway.cameras import make  # noqa: E402
from gateway.domain import Frame, TransferFunction  # noqa: E402
from gateway.lru import LruDict  # noqa: E402
from gateway.protocol import render  # noqa: E402
from gateway.session import ladder as ladder_module  # noqa: E402
from gateway.session.ladder import (CHEAPEST, FRESH_S, OVERHEAD_FRAMES, PROBE_EVERY_S,  # noqa: E402
                                    RUNGS, UP_MARGIN, Ladder, RungCosts)
from gateway.session.planner import Planner  # noqa: E402
from gateway.session.scene import Scene  # noqa: E402

RAY_SHARE = (1.0, 0.671875, 0.35546875, 0.109375)
FRAME_S = 0.05  # a frame every 50 ms: 20 fps
BUDGET_MS = 1000 * FRAME_S


def linear(fixed, per_pixel, per_sample):
    """A cluster whose frame costs `fixed` plus so much per full frame's pixels and samples."""
    def cost(r):
        rung = RUNGS[r]
        pixels = rung.scale ** 2
        return fixed + per_pixel * pixels + per_sample * pixels * RAY_SHARE[rung.level] / rung.step
    return cost


def fly(ladder, costs, cost, frames, start=0.0, overhead_ms=0.0, noise=None):
    """`frames` moving frames a frame interval apart, each rendered at the ladder's choice at
    `cost` (times a factor from `noise`, if given): the rungs chosen."""
    chosen = []
    for i in range(frames):
        now = start + i * FRAME_S
        r = ladder.choose(costs, BUDGET_MS, now)
        costs.learn(r, cost(r) * (noise() if noise else 1.0), overhead_ms, now)
        chosen.append(r)
    return chosen


def best_fitting(cost, budget):
    return next(r for r in range(len(RUNGS)) if cost(r) <= budget)


def test_the_rungs_start_at_the_still_frame_and_neighbours_are_close_in_cost():
    assert (RUNGS[0].scale, RUNGS[0].level, RUNGS[0].step) == (1, 0, 1)
    work = [(r.scale ** 2, r.scale ** 2 * RAY_SHARE[r.level] / r.step) for r in RUNGS]
    for (p0, s0), (p1, s1) in zip(work, work[1:]):
        assert p1 < p0 or (p1 == p0 and s1 < s0)  # fewer pixels, or as many and fewer samples
        assert p0 <= 2.25 * p1 and s0 <= 2.25 * s1  # what the probe at twice the rate relies on


def test_with_nothing_known_the_ladder_starts_at_the_cheapest_rung():
    costs = RungCosts(RAY_SHARE)
    assert costs.predicted(now=0) == [math.inf] * len(RUNGS)
    assert Ladder().choose(costs, BUDGET_MS, now=0) == CHEAPEST


def test_a_rung_that_fits_is_taken():
    cost = linear(4, 30, 60)
    costs = RungCosts(RAY_SHARE)
    for r in range(len(RUNGS)):
        costs.learn(r, cost(r), 0, now=0)
    for budget in (200, BUDGET_MS, 20, 10):
        assert Ladder().choose(costs, budget, now=0.1) == best_fitting(cost, budget)
    assert Ladder().choose(costs, 1, now=0.1) == CHEAPEST  # nothing fits: the cheapest


def test_rungs_not_tried_are_predicted_from_those_measured():
    cost = linear(6, 30, 60)
    costs = RungCosts(RAY_SHARE)
    tried = (CHEAPEST, 9, 6)  # three rungs whose pixels and samples are not in proportion
    for i, r in enumerate(tried):
        costs.learn(r, cost(r), 0, now=i * FRAME_S)
    predicted = costs.predicted(now=10.0)  # none fresh: all from the model
    assert predicted == pytest.approx([cost(r) for r in range(len(RUNGS))], rel=0.02)
    # The best rung predicted to fit with the margin was never tried: it is taken at once.
    target = best_fitting(lambda r: cost(r) / UP_MARGIN, BUDGET_MS)
    assert target not in tried
    ladder = Ladder()
    ladder.rung, ladder.probed_at = CHEAPEST, 10.0  # a probe now would try the rung above it
    assert ladder.choose(costs, BUDGET_MS, now=10.0) == target


def test_with_one_rung_measured_the_larger_rungs_are_overestimated_not_under():
    cost = linear(5, 30, 60)  # a fixed cost the one measurement cannot tell from the work
    costs = RungCosts(RAY_SHARE)
    costs.learn(CHEAPEST, cost(CHEAPEST), 0, now=0)
    predicted = costs.predicted(now=10.0)
    assert all(predicted[r] >= cost(r) for r in range(CHEAPEST))
    assert all(math.isfinite(p) for p in predicted)


def test_after_a_few_frames_the_ladder_holds_the_best_rung_that_fits():
    for cost in (linear(5, 30, 60), linear(4, 36, 60), linear(2, 10, 120)):
        chosen = fly(Ladder(), RungCosts(RAY_SHARE), cost, 140)  # 7 s
        assert chosen[0] == CHEAPEST
        assert cost(chosen[4]) >= BUDGET_MS / 2  # the budget is spent within a few frames
        target = best_fitting(cost, BUDGET_MS)
        last = chosen[-40:]
        assert Counter(last).most_common(1)[0][0] == target
        probes = [r for r in last if r != target]  # of the rung above, which does not fit
        assert set(probes) <= {target - 1} and len(probes) <= 40 * FRAME_S / FRESH_S + 1


def test_a_rung_that_turns_slow_steps_down_at_its_second_slow_frame():
    cost = linear(5, 30, 60)
    ladder, costs = Ladder(), RungCosts(RAY_SHARE)
    held = fly(ladder, costs, cost, 100)[-1]
    now = 100 * FRAME_S
    assert ladder.choose(costs, BUDGET_MS, now) == held
    costs.learn(held, 3 * BUDGET_MS, 0, now)  # the machine busy for a moment: kept
    assert ladder.choose(costs, BUDGET_MS, now + FRAME_S) == held
    costs.learn(held, 3 * BUDGET_MS, 0, now + FRAME_S)  # busy: down at once
    assert ladder.choose(costs, BUDGET_MS, now + 2 * FRAME_S) > held


def test_the_overhead_outside_the_cluster_comes_off_the_budget():
    cost = linear(5, 30, 60)
    chosen = fly(Ladder(), RungCosts(RAY_SHARE), cost, 100, overhead_ms=20)
    assert chosen[-1] == best_fitting(cost, BUDGET_MS - 20) > best_fitting(cost, BUDGET_MS)


def test_the_overhead_is_the_least_of_the_last_frames():
    costs = RungCosts(RAY_SHARE)
    for i, overhead in enumerate([3.0, 40.0, 5.0, 30.0]):  # queueing behind other frames only adds
        costs.learn(CHEAPEST, 10, overhead, now=i * FRAME_S)
    assert costs.overhead_ms == 3
    for i in range(OVERHEAD_FRAMES):
        costs.learn(CHEAPEST, 10, 8.0, now=1 + i * FRAME_S)
    assert costs.overhead_ms == 8


def test_frames_at_twice_the_target_rate_try_the_rung_above(monkeypatch):
    monkeypatch.setattr(ladder_module, "PROBE_REACH", 0.0)  # no probe of a rung for its guess
    above, current = CHEAPEST - 1, CHEAPEST  # 2.25 times the pixels and samples
    for ms, probed in ((0.45 * BUDGET_MS, True), (0.55 * BUDGET_MS, False)):
        costs = RungCosts(RAY_SHARE)
        costs.learn(current, ms, 0, now=0)
        assert costs.predicted(now=0)[above] > UP_MARGIN * BUDGET_MS  # not taken for its guess
        ladder = Ladder()
        ladder.rung = current
        assert ladder.choose(costs, BUDGET_MS, now=0) == (above if probed else current)
        if probed:
            costs.learn(above, 0.8 * BUDGET_MS, 0, now=0)  # cheaper than guessed: kept
            assert ladder.choose(costs, BUDGET_MS, now=FRAME_S) == above


def test_a_probe_that_does_not_fit_steps_back_and_waits_before_the_next():
    base = linear(5, 30, 60)
    held = best_fitting(base, BUDGET_MS)
    scale = 1.1 * BUDGET_MS / base(held - 1)  # the rung above is a little too slow
    cost = lambda r: scale * base(r)  # noqa: E731
    assert BUDGET_MS / 2 < cost(held) <= BUDGET_MS  # frames not at twice the rate
    chosen = fly(Ladder(), RungCosts(RAY_SHARE), cost, 400)[100:]
    assert set(chosen) == {held, held - 1}
    probes = [i for i, r in enumerate(chosen) if r == held - 1]
    assert all(chosen[i + 1] == held for i in probes[:-1])  # back down the next frame
    # The next probe of the same rung waits until its measurement is stale.
    assert all(b - a >= max(FRESH_S, PROBE_EVERY_S) / FRAME_S for a, b in zip(probes, probes[1:]))
    assert len(probes) >= 300 * FRAME_S / (FRESH_S + PROBE_EVERY_S)  # but it comes


def test_after_a_busy_spell_the_ladder_comes_back_up():
    cost = linear(5, 30, 60)
    ladder, costs = Ladder(), RungCosts(RAY_SHARE)
    held = fly(ladder, costs, cost, 100)[-1]
    busy = fly(ladder, costs, lambda r: 3 * cost(r), 40, start=5.0)
    assert busy[-1] > held
    calm = fly(ladder, costs, cost, 200, start=7.0)  # 10 s
    assert Counter(calm[-40:]).most_common(1)[0][0] == held
    assert set(calm[-40:]) <= {held, held - 1}  # and probes of the rung above


def test_noisy_costs_around_a_boundary_do_not_flip_the_rung_every_frame():
    base = linear(5, 40, 80)
    boundary = best_fitting(base, BUDGET_MS)
    scale = BUDGET_MS / base(boundary)  # that rung costs the budget, give or take 20%
    rng = random.Random(18)
    frames = 400  # 20 s
    chosen = fly(Ladder(), RungCosts(RAY_SHARE), lambda r: scale * base(r), frames,
                 noise=lambda: rng.uniform(0.8, 1.2))
    changes = sum(a != b for a, b in zip(chosen[20:], chosen[21:]))
    # A probe up and back is two changes; the same rung is probed again once its measurement
    # is stale.
    assert changes <= 2 * (frames * FRAME_S / max(FRESH_S, PROBE_EVERY_S)) + 4
    assert set(chosen[20:]) <= {boundary - 1, boundary, boundary + 1}


def test_frames_held_up_by_other_work_do_not_hold_the_ladder_down():
    # On a shared machine one frame in twelve or so takes several times its time: the rung held
    # is on average at most one below the one held without them.
    cost = linear(6, 60, 150)
    lost = []
    for seed in range(8):
        held = []
        for spikes in (0, 0.08):
            rng = random.Random(seed)
            chosen = fly(Ladder(), RungCosts(RAY_SHARE), cost, 200, noise=lambda: (
                rng.uniform(3, 8) if rng.random() < spikes else rng.uniform(0.8, 1.3)))
            held.append(statistics.median(chosen[20:]))
        lost.append(held[1] - held[0])
    assert statistics.mean(lost) <= 1


def test_broken_measurements_teach_nothing():
    costs = RungCosts(RAY_SHARE)
    for bad in (math.nan, math.inf, -5.0, 1e300):
        costs.learn(3, bad, bad, now=0)
    assert costs.measured() == [] and costs.overhead_ms == 0
    costs.learn(3, 20.0, math.nan, now=0)
    assert costs.measured() == [20.0] and all(math.isfinite(p) for p in costs.predicted(now=9))


def test_the_state_stays_bounded():
    costs, ladder = RungCosts(RAY_SHARE), Ladder()
    rng = random.Random(3)
    for i in range(5000):
        r = ladder.choose(costs, BUDGET_MS, now=i * FRAME_S)
        costs.learn(r if i % 7 else rng.randrange(len(RUNGS)), rng.uniform(1, 200),
                    rng.uniform(0, 10), now=i * FRAME_S)
    assert len(costs.ms) == len(costs.at) == len(RUNGS)
    assert len(costs.overheads) == OVERHEAD_FRAMES


# -- the planner at a rung ----------------------------------------------------------------------

def planner(step=None):
    service = SimpleNamespace(core=SimpleNamespace(ray_share=RAY_SHARE, step=(0.01, 100.0), default_step=1.0),
                              rung_costs=LruDict(4), config=SimpleNamespace(target_fps=20.0),
                              moving_sessions=lambda: 1)
    service.settings = lambda w, h, step=None, level=0, **_: render.RenderSettings(
        width=w, height=h, resolution_level=level, **({} if step is None else {"step": step}))
    scene = Scene(service, "s", on_change=lambda: None)
    scene.dataset, scene.width, scene.height, scene.step = SimpleNamespace(id="ct"), 800, 600, step
    scene.tf = TransferFunction("t", 1, render.TransferFunction())
    scene.set_camera(make((0, 0, 10), (0, 0, 0), (0, 1, 0)), moving=True)
    return Planner(service, scene), scene


def test_a_moving_frame_is_asked_at_its_rung_size_and_step():
    p, scene = planner()
    order = p.next(in_flight=0, playback=None)
    assert order.rung == CHEAPEST
    s = p.settings(order)
    rung = RUNGS[CHEAPEST]
    assert (s.width, s.height) == (round(800 * rung.scale), round(600 * rung.scale))
    assert rung.step == 2 and s.step == 2  # the core's default step, doubled
    p, scene = planner(step=0.5)
    assert p.settings(p.next(in_flight=0, playback=None)).step == 1.0
    p, scene = planner(step=80.0)  # within the core's limit
    assert p.settings(p.next(in_flight=0, playback=None)).step == 100.0


def test_the_planner_teaches_the_rung_its_cost_and_the_overhead():
    p, scene = planner()
    order = p.next(in_flight=0, playback=None)
    frame = Frame(b"", render.IMAGE_FORMAT_JPEG, 100, 75, render.FrameStats(ms=12.0), 15.0)
    p.learn(order, frame, round_trip_ms=16.0)
    assert p.costs().measured() == [12.0] and p.costs().overhead_ms == 4.0
    assert p.costs() is order.costs


# -- what the rungs look like ---------------------------------------------------------------------

def test_a_rung_that_looks_no_better_than_a_cheaper_one_is_passed_over():
    # Before: the ladder took the first rung that fits in the MRIs' order, whatever a dataset's
    # stills said of it.
    cost = linear(2, 10, 120)
    target = best_fitting(cost, BUDGET_MS)
    costs = RungCosts(RAY_SHARE)
    assert Counter(fly(Ladder(), costs, cost, 140)[-40:]).most_common(1)[0][0] == target
    costs.learn_quality(target, 31.0)
    costs.learn_quality(target + 1, 33.0)  # cheaper, and measured to look better
    ladder = Ladder()
    last = fly(ladder, costs, cost, 140, start=10.0)[-40:]
    assert target not in last and Counter(last).most_common(1)[0][0] == target + 1
    # A rung not measured is not passed over, and a measurement moves a rung's figure halfway.
    assert not costs.dominated(target - 1) and not costs.dominated(CHEAPEST)
    costs.learn_quality(target, 37.0)
    assert costs.quality_db[target] == 34.0 and not costs.dominated(target)


def test_a_broken_quality_teaches_nothing():
    costs = RungCosts(RAY_SHARE)
    for rung, db in ((0, math.nan), (0, math.inf), (-1, 30.0), (len(RUNGS), 30.0)):
        costs.learn_quality(rung, db)
    assert all(math.isnan(q) for q in costs.quality_db)
