"""Playback of a flight path in a live session: by the wall clock (path time follows real time,
times a speed), or frame-exact (one full frame every 1/fps of path time, however long each
takes), and the FlightPathControl messages that drive it."""
from __future__ import annotations

import math
import time
from collections.abc import Callable

from ..cameras import FlightPath
from ..errors import invalid
from ..protocol import session as spb


class Playback:
    def __init__(self, path_id: str, path: FlightPath, loop: bool, frame_exact: bool,
                 fps: float, speed: float):
        self.id, self.path, self.loop, self.frame_exact = path_id, path, loop, frame_exact
        self.fps, self.speed = fps or 30.0, speed or 1.0
        self.time = 0.0
        self.playing = False
        self._wall0 = self._time0 = 0.0

    def play(self, at: float | None = None) -> None:
        if at is not None:
            self.time = min(max(at, 0.0), self.path.duration)
        if self.time >= self.path.duration and not self.frame_exact:
            self.time = 0.0
        self.playing = True
        self._wall0, self._time0 = time.perf_counter(), self.time

    def pause(self) -> None:
        self.playing = False

    def seek(self, at: float) -> None:
        was = self.playing
        self.time = min(max(at, 0.0), self.path.duration)
        if was:
            self.play()

    def advance_clock(self) -> None:
        """Wall-clock playback: path time follows real time (times speed)."""
        if not self.playing or self.frame_exact:
            return
        t = self._time0 + (time.perf_counter() - self._wall0) * self.speed
        if t > self.path.duration:
            if self.loop and self.path.duration > 0:
                t %= self.path.duration
            else:
                t, self.playing = self.path.duration, False
        self.time = t

    def advance_frame(self) -> None:
        """Frame-exact playback: the next frame, 1/fps of path time on, when the last is shown."""
        t = self.time + 1 / self.fps
        if t > self.path.duration + 1e-9:
            if self.loop:
                t = 0.0
            else:
                t, self.playing = self.path.duration, False
        self.time = t

    def state(self) -> spb.PlaybackState:
        return spb.PlaybackState(path=self.id, time_s=self.time, duration_s=self.path.duration,
                                 playing=self.playing, loop=self.loop, frame_exact=self.frame_exact)


def control(current: Playback | None, c: spb.FlightPathControl,
            path: Callable[[str], FlightPath]) -> Playback:
    """The playback after a control message (`path` finds a flight path by id); STOP pauses it,
    and the session then drops it."""
    A = spb.FlightPathControl
    time_s = c.time_s if c.HasField("time_s") else None
    if time_s is not None and not math.isfinite(time_s):
        raise invalid("flight path time must be a finite number")
    if c.fps and not (math.isfinite(c.fps) and 1 <= c.fps <= 240):
        raise invalid("flight path fps must be between 1 and 240")
    if c.speed and not (math.isfinite(c.speed) and 0.01 <= c.speed <= 100):
        raise invalid("flight path speed must be between 0.01 and 100")
    if c.action == A.ACTION_PLAY:
        if c.path or current is None:
            current = Playback(c.path, path(c.path), c.loop, c.frame_exact, c.fps, c.speed)
        else:
            current.loop, current.frame_exact = c.loop, c.frame_exact
        current.play(time_s)
    elif current is None:
        raise invalid("no flight path is playing")
    elif c.action in (A.ACTION_PAUSE, A.ACTION_STOP):
        current.pause()
    elif c.action == A.ACTION_SEEK:
        if time_s is None:
            raise invalid("seek needs time_s")
        current.seek(time_s)
    else:
        raise invalid("flight path action must be play, pause, seek or stop")
    return current
