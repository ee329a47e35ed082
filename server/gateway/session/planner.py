"""What a live session asks the cluster for next. While the user moves, every frame comes from the
ladder's best rung for the frame budget (ladder.py), and every frame's time teaches the ladder;
once still, the session refines in steps to a full-resolution, high-quality frame, then to the
mean of a few jittered frames of it (OSPRay's accumulation: no sampling grain); during
frame-exact playback, every frame is the full-resolution one. A scene version is asked for once per
rung, so a stale camera is never queued."""
from __future__ import annotations

import time
from dataclasses import dataclass

from .. import cameras
from ..domain import Camera, Frame
from ..protocol import render, session as spb
from ..service import Service
from .ladder import RUNGS, Ladder, RungCosts
from .playback import Playback
from .quality import QualityProbe
from .scene import Scene

# JPEG quality while moving: at 60, reduced frames lost 3-8 dB to JPEG's blocks once stretched
# over the viewport (CT head at half size: lossless 44.1 dB, q90 39.1, q60 35.9), for 17 against
# 30 KB a 960x540 frame at q90.
MOVING_QUALITY = 85
REFINING_QUALITY = 85  # the steps of a still scene before its full-resolution frame
# The last step of a still scene: the mean of this many jittered full-resolution frames. The CT
# head against step 1/8: one frame 45.3 dB, 4 frames 50.3 dB, 8 frames 51.4 dB (bench/RESULTS.md).
STILL_ACCUMULATE = 4
# A stop shows a rung between the moving frames and the full-resolution frame only when that
# frame is predicted to take longer than this (issue 18: the refined frame within 250 ms of a
# stop); otherwise the step between would only delay it.
STILL_WITHIN_MS = 250.0


@dataclass(frozen=True)
class Step:
    """One frame of a still scene's refinement: a rung, and how many jittered frames it averages."""
    rung: int
    accumulate: int = 1


@dataclass(frozen=True)
class FrameOrder:
    """A frame asked of the cluster: the scene at one version, at one rung of the ladder."""
    version: int
    rung: int
    quality: int      # 0: PNG
    final: bool       # a full-resolution, high-quality frame of a still scene
    camera: Camera
    camera_sequence: int
    client_time_ms: float
    playback: spb.PlaybackState | None
    costs: RungCosts  # of this kind of frame, which its time teaches
    accumulate: int = 1  # the mean of this many jittered frames

    def message(self, frame: Frame, sequence: int) -> spb.Frame:
        """The Frame message for the client, from what the cluster rendered."""
        rung = RUNGS[self.rung]
        out = spb.Frame(sequence=sequence, image=frame.image, format=frame.format,
                        width=frame.width, height=frame.height, resolution_level=rung.level,
                        scale=rung.scale, quality=self.quality, refined=self.final,
                        camera=cameras.to_proto(self.camera), camera_sequence=self.camera_sequence,
                        client_time_ms=self.client_time_ms, render_ms=frame.render_ms)
        out.stats.CopyFrom(frame.stats)
        if self.playback is not None:
            out.playback.CopyFrom(self.playback)
        return out


class Planner:
    def __init__(self, service: Service, scene: Scene):
        self.service, self.scene = service, scene
        self.ladder = Ladder()
        self.requested = (-1, -1)    # (version, rung) last asked for
        self.refine: list[Step] = []  # still to render for a still scene, the accumulation last
        self.finalised = -1           # version whose last step was asked for
        self.rung = 0                # the last moving frame's
        self.unavailable = False     # the cluster is down: nothing is asked until a retry
        self.probe = QualityProbe()  # the last moving frame, for the still frame to judge

    def costs(self) -> RungCosts:
        """What each rung costs, shared by every session that renders the same kind of frame (a
        new session starts from what the others learnt)."""
        kind, known = self.scene.kind(), self.service.rung_costs
        if kind not in known:
            known[kind] = RungCosts(self.service.core.ray_share)
        return known[kind]

    def choose_rung(self) -> int:
        # The cluster renders one frame at a time for all sessions in turn: to hold its frame
        # rate, each moving session's frame must fit its share of the frame interval.
        interval = 1000 / self.scene.target_fps / max(1, self.service.moving_sessions())
        return self.ladder.choose(self.costs(), interval, time.perf_counter())

    def next(self, in_flight: int, playback: Playback | None) -> FrameOrder | None:
        scene = self.scene
        if scene.camera is None or scene.tf is None or self.unavailable:
            return None
        if playback and playback.frame_exact and playback.playing:
            if in_flight or self.requested[0] == scene.version:
                return None
            return self._order(0, scene.final_quality, True, playback)
        if scene.moving:
            if self.requested[0] == scene.version:
                return None
            self.rung = self.choose_rung()
            self.refine = []
            return self._order(self.rung, MOVING_QUALITY, False, playback)
        # Still: refine in steps once nothing else is out: a rung between, the full-resolution
        # frame (what a stop waits for), then the accumulated one.
        if self.finalised == scene.version or in_flight:
            return None
        if self.requested[0] != scene.version or not self.refine:
            self.refine = self.refinement(self.rung if self.requested[0] == scene.version else 0)
        step = self.refine.pop(0)
        if not self.refine:
            self.finalised = scene.version
        final = step.rung == 0
        return self._order(step.rung, scene.final_quality if final else REFINING_QUALITY, final, playback,
                           step.accumulate)

    def refinement(self, start: int) -> list[Step]:
        """The frames of a still scene after a moving frame at rung `start`."""
        steps = [Step(0)]
        if start >= 2 and self.costs().predicted(time.perf_counter())[0] > STILL_WITHIN_MS:
            steps.insert(0, Step(start // 2))
        if STILL_ACCUMULATE > 1:
            steps.append(Step(0, STILL_ACCUMULATE))
        return steps

    def _order(self, rung: int, quality: int, final: bool, playback: Playback | None,
               accumulate: int = 1) -> FrameOrder:
        s = self.scene
        self.requested = (s.version, rung)
        return FrameOrder(s.version, rung, quality, final, s.camera, s.camera_sequence,
                          s.client_time_ms, playback.state() if playback else None, self.costs(),
                          accumulate)

    def settings(self, order: FrameOrder) -> render.RenderSettings:
        """What the cluster renders for `order`: the scene at its rung."""
        s, rung = self.scene, RUNGS[order.rung]
        w, h = max(1, round(s.width * rung.scale)), max(1, round(s.height * rung.scale))
        # Frames in motion sample far bricks from coarser levels where the dataset has them
        # (a brick store); the refined frame at rest is exact.
        settings = s.render_settings(w, h, rung.level, multiresolution=not order.final)
        if rung.step != 1:
            settings.step = min(self.service.core.step[1], (s.step or self.service.core.default_step) * rung.step)
            # A coarse step draws rings of its samples on surfaces; jittered, a new pattern of
            # fine noise each frame instead, which motion hides.
            settings.jitter = 1 + order.version % 64
        return settings

    @staticmethod
    def learn(order: FrameOrder, frame: Frame, round_trip_ms: float) -> None:
        """`frame` came back for `order`, `round_trip_ms` after it was asked for. The cluster's
        own time on it is the rung's cost (queueing behind other frames is not); the rest of the
        round trip is overhead. An accumulated frame costs several of its rung and teaches nothing."""
        if order.accumulate > 1:
            return
        ms = frame.stats.ms or frame.render_ms
        order.costs.learn(order.rung, ms, round_trip_ms - ms, time.perf_counter())

    def pause(self) -> None:
        """The cluster is unavailable: nothing is asked until resume(), then the scene again."""
        self.unavailable = True
        self.requested = (-1, -1)
        self.finalised = -1

    def resume(self) -> None:
        self.unavailable = False
