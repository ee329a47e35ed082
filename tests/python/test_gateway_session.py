"""A live session's logic without sockets: the flood guard, what the planner asks for next, and
flight-path controls (the resolution ladder's choice: test_ladder.py); the core's defaults as the gateway reads
them; and the bounds on what the gateway remembers across sessions."""
from __future__ import annotations

import asyncio
import math
import sys
import time
from types import SimpleNamespace

import pytest

from gateway_harness import BUILD, ROOT
from gateway_inprocess import FakeCluster, config

sys.path.insert(0, str(ROOT / "server"))
from gateway.cameras import make  # noqa: E402
from gateway.cluster import Cluster  # noqa: E402
from gateway.core_defaults import CoreDefaults  # noqa: E402
from gateway.domain import Frame, TransferFunction  # noqa: E402
from gateway.errors import ApiError  # noqa: E402
from gateway.protocol import render, session as spb  # noqa: E402
from gateway.service import Service  # noqa: E402
from gateway.session.flood import FloodGuard  # noqa: E402
from gateway.session.ladder import CHEAPEST, RUNGS, RungCosts  # noqa: E402
from gateway.session.planner import MOVING_QUALITY, REFINING_QUALITY, STILL_ACCUMULATE, Planner  # noqa: E402
from gateway.session.playback import control  # noqa: E402
from gateway.session.scene import Scene  # noqa: E402

RAY_SHARE = (1.0, 0.671875, 0.35546875, 0.109375)


def test_the_core_defaults_come_from_the_render_binary():
    core = CoreDefaults.ask(BUILD / "bin" / "rendasunder-render")
    assert core.step == (0.01, 100) and core.transfer_function_points == 4096
    assert (core.width, core.height) == (800, 600)
    assert (core.orbit.azimuth, core.orbit.elevation, core.orbit.distance) == (30, 20, 3)
    assert core.ray_share == pytest.approx(RAY_SHARE)
    assert all(r.level < len(core.ray_share) for r in RUNGS)


# -- the flood guard ----------------------------------------------------------------------------

def test_beyond_the_limit_the_rest_of_the_second_is_refused():
    guard = FloodGuard(limit=3, now=0.0)
    assert [guard.count(0.1 * i) for i in range(5)] == [True, True, True, False, False]
    assert guard.count(1.0) and guard.flooded_seconds == 1 and not guard.closing
    assert guard.count(2.5) and guard.flooded_seconds == 0  # a calm second forgives


def test_three_flooded_seconds_in_a_row_close_the_session():
    guard = FloodGuard(limit=2, now=0.0)
    for second in range(3):
        for i in range(5):
            guard.count(second + 0.1 * i)
    assert not guard.closing
    assert not guard.count(3.0) and guard.closing
    assert guard.reason() == "message flood: over 2 messages a second for 3 s"


# -- the planner --------------------------------------------------------------------------------

def planner(moving_sessions=1):
    costs: dict = {}
    service = SimpleNamespace(core=SimpleNamespace(ray_share=RAY_SHARE, step=(0.01, 100.0), default_step=1.0), rung_costs=costs,
                              config=SimpleNamespace(target_fps=20.0),
                              moving_sessions=lambda: moving_sessions)
    scene = Scene(service, "s", on_change=lambda: None)
    scene.dataset, scene.width, scene.height = SimpleNamespace(id="ct"), 320, 240
    scene.tf = TransferFunction("t", 1, render.TransferFunction())
    scene.set_camera(make((0, 0, 10), (0, 0, 0), (0, 1, 0)), moving=False)
    return Planner(service, scene), scene


def test_a_still_scene_gets_its_full_frame_then_the_mean_of_jittered_ones():
    p, scene = planner()
    order = p.next(in_flight=0, playback=None)
    assert (order.rung, order.final, order.quality, order.accumulate) == (0, True, 90, 1)
    assert order.version == scene.version and order.camera == scene.camera
    assert p.next(in_flight=1, playback=None) is None  # the accumulation waits for it
    mean = p.next(in_flight=0, playback=None)
    assert (mean.rung, mean.final, mean.accumulate) == (0, True, STILL_ACCUMULATE)
    # An accumulated frame costs several of its rung: it teaches the ladder nothing.
    p.learn(mean, Frame(b"", render.IMAGE_FORMAT_JPEG, 320, 240, render.FrameStats(ms=400.0), 400.0), 401.0)
    assert p.service.rung_costs[scene.kind()].measured() == []
    assert p.next(in_flight=0, playback=None) is None  # asked for once
    scene.lossless = True
    scene.changed()
    assert p.next(in_flight=0, playback=None).quality == 0  # PNG


def test_label_maps_and_gradient_opacity_learn_costs_of_their_own():
    # Before: a label map's frames (3x a scalar's) taught the costs of the scalar scene's kind.
    _, scene = planner()
    scalar = scene.kind()
    scene.tf = TransferFunction("l", 1, render.TransferFunction(labels=[render.TransferFunction.LabelColor(id=1, a=1)]))
    labels = scene.kind()
    scene.tf = TransferFunction("g", 1, render.TransferFunction(
        gradient_opacity=[render.TransferFunction.GradientPoint(magnitude=1, factor=1)]))
    assert len({scalar, labels, scene.kind()}) == 3


def test_moving_frames_come_from_the_ladder_then_refine_in_steps():
    p, scene = planner()
    scene.set_camera(make((0, 0, 12), (0, 0, 0), (0, 1, 0)), moving=True)
    first = p.next(in_flight=0, playback=None)
    assert (first.rung, first.final, first.quality) == (CHEAPEST, False, MOVING_QUALITY)
    assert p.next(in_flight=1, playback=None) is None  # this version is already asked for
    p.learn(first, Frame(b"", render.IMAGE_FORMAT_JPEG, 80, 60, render.FrameStats(ms=5.0), 6.0), 7.0)
    assert p.service.rung_costs[scene.kind()].measured() == [5.0]
    p.costs().learn(0, 400.0, 0, time.perf_counter())  # the full frame takes long
    scene.moving = False
    assert p.next(in_flight=1, playback=None) is None  # refining waits for what is out
    step = p.next(in_flight=0, playback=None)
    assert (step.rung, step.final, step.quality) == (CHEAPEST // 2, False, REFINING_QUALITY)
    final = p.next(in_flight=0, playback=None)
    assert (final.rung, final.final, final.quality, final.accumulate) == (0, True, 90, 1)
    assert p.next(in_flight=0, playback=None).accumulate == STILL_ACCUMULATE
    assert p.next(in_flight=0, playback=None) is None


def test_coarse_steps_are_jittered_anew_each_frame_and_full_steps_not(tmp_path):
    # Before: a step-2 rung drew the same rings of its samples on every moving frame.
    service = Service(config(tmp_path), FakeCluster())
    scene = Scene(service, "s", on_change=lambda: None)
    scene.dataset, scene.width, scene.height = service.datasets.get("ct"), 320, 240
    planner = Planner(service, scene)
    coarse = next(i for i, r in enumerate(RUNGS) if r.step == 2.0)
    jitters = set()
    for version in range(3):
        order = SimpleNamespace(rung=coarse, final=False, version=version)
        jitters.add(planner.settings(order).jitter)
    assert 0 not in jitters and len(jitters) == 3
    assert planner.settings(SimpleNamespace(rung=0, final=True, version=0)).jitter == 0
    service.store.close()


def test_a_stop_goes_straight_to_the_full_frame_when_it_comes_soon():
    # Before: always a rung between, which delayed the full frame by that rung's time.
    p, scene = planner()
    p.costs().learn(0, 120.0, 0, time.perf_counter())
    scene.set_camera(make((0, 0, 12), (0, 0, 0), (0, 1, 0)), moving=True)
    assert p.next(in_flight=0, playback=None).rung >= 2  # a rung between would be rung // 2
    scene.moving = False
    full = p.next(in_flight=0, playback=None)
    assert (full.rung, full.final, full.accumulate) == (0, True, 1)


def test_the_frame_budget_is_shared_by_the_moving_sessions():
    for sessions, rung in ((1, 3), (4, 7)):
        p, scene = planner(moving_sessions=sessions)
        costs = p.service.rung_costs[scene.kind()] = RungCosts(RAY_SHARE)
        for r, at in enumerate(RUNGS):  # 100, 66.7, 56.2, 37.5, ...; 25, 16.7, 12.5, ...
            costs.learn(r, 100 * at.scale ** 2 / at.step, 0, time.perf_counter())
        scene.set_camera(make((0, 0, 12), (0, 0, 0), (0, 1, 0)), moving=True)
        assert p.next(in_flight=0, playback=None).rung == rung  # 50 ms, or 12.5 ms each


def test_nothing_is_asked_while_the_cluster_is_unavailable():
    p, scene = planner()
    assert p.next(in_flight=0, playback=None).final
    p.pause()
    assert p.next(in_flight=0, playback=None) is None
    p.resume()
    assert p.next(in_flight=0, playback=None).final  # the same scene again


# -- flight-path controls -----------------------------------------------------------------------

def test_flight_path_controls_are_checked():
    A = spb.FlightPathControl
    for c, message in ((A(action=A.ACTION_PAUSE), "no flight path is playing"),
                       (A(action=A.ACTION_PLAY, path="p", time_s=math.inf), "finite"),
                       (A(action=A.ACTION_PLAY, path="p", fps=1000), "fps"),
                       (A(action=A.ACTION_PLAY, path="p", speed=1000), "speed")):
        with pytest.raises(ApiError, match=message):
            control(None, c, path=lambda pid: pytest.fail("no path is needed"))


# -- what the gateway remembers (issue 16) ------------------------------------------------------

def test_rung_costs_are_kept_for_the_256_kinds_of_frame_used_last(tmp_path):
    # Before: a cost list for every kind ever seen, and every viewport is a kind.
    service = Service(config(tmp_path), FakeCluster())
    scene = Scene(service, "s", on_change=lambda: None)
    scene.dataset, scene.height = service.datasets.get("ct"), 8
    planner = Planner(service, scene)
    for width in range(1, 301):
        scene.width = width
        planner.costs().learn(0, float(width), 0, now=0)
        scene.width = 1
        planner.costs()  # in use all along: kept
    assert len(service.rung_costs) == 256
    kinds = {w: ("ct", w, 8, None, False, "composite", (False, False)) for w in (1, 45, 46, 300)}
    kept = {w: service.rung_costs[k].ms[0] for w, k in kinds.items() if k in service.rung_costs}
    assert kept == {1: 1.0, 46: 46.0, 300: 300.0}  # the 44 used longest ago are forgotten
    service.store.close()


def test_the_cluster_connection_remembers_the_last_1024_transfer_functions_it_sent():
    # Before: every (id, version) ever sent, and each session's edit is a new version.
    cluster = Cluster("tcp://127.0.0.1:1")
    bodies = []

    async def exchange(request, timeout_s):
        bodies.append(request.transfer_function.HasField("body"))
        return render.FrameResult(request_id=request.request_id, format=request.format, image=b"\xff\xd8\xff"), 1.0

    cluster._exchange = exchange
    body = render.TransferFunction()
    body.opacity.add(value=0, alpha=0)

    async def frames(versions):
        for v in versions:
            await cluster.render("ct", render.Camera(), render.RenderSettings(),
                                 TransferFunction("session-s", v, body))

    asyncio.run(frames(range(1, 2001)))
    assert len(cluster._sent_tfs) == 1024 and all(bodies)
    bodies.clear()
    # 977 to 2000 are known; 977, used again, stays, so 976 coming back drops 978.
    asyncio.run(frames([2000, 977, 976, 978]))
    assert bodies == [False, False, True, True]
    cluster._ctx.destroy(linger=0)
