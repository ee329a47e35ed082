"""A live session: one browser tab on the WebSocket at /ws.

Three loops run together: receiving client messages, a 60 Hz tick (joystick flying, flight-path
playback, noticing that the user stopped moving), and rendering. Rendering is latest-wins: the
session keeps one current scene (camera, transfer function, settings, viewport) and a version
number that every change bumps; it asks the cluster for the current scene whenever fewer than
`in_flight_per_session` frames are out, so a stale camera is never queued and a slow client
simply gets fewer frames.

Dynamic resolution (thesis Fig. 2.7) holds a target frame rate while the user moves: a ladder of
rungs from full resolution down (the core's resolution levels, then smaller images), the cost of
each rung measured as frames come back, and every moving frame taken from the best rung whose
predicted time fits the frame budget. Once still, the session refines in steps to a full
resolution, high-quality frame.
"""
from __future__ import annotations

import logging
import math
import time
import uuid
from dataclasses import dataclass

import anyio
from google.protobuf.message import DecodeError
from starlette.websockets import WebSocket, WebSocketDisconnect

from . import cameras, flightpaths
from .cluster import TransferFunction
from .errors import ApiError, invalid
from .protocol import render, session as spb
from .service import Service, check_clip
from .transfer_functions import to_proto as tf_proto, validate_json, from_proto as tf_json

log = logging.getLogger("rendasunder.gateway")

# (image scale, core resolution level): best first, each casting fewer rays than the one before.
# Costs are learnt per rung as frames come back.
LADDER = [(1.0, 0), (1.0, 1), (1.0, 2), (1.0, 3), (0.5, 2), (0.5, 3), (0.25, 3)]
# Share of a full frame's rays cast at each core level (server/core/dynamic_resolution.h: bands of
# 1/4, 5/16 and 7/16 of the screen at strides 2^clamp(band + level - 2, 0, 2)).
RAY_SHARE = [1.0, 0.672, 0.355, 0.109]
MOVING_QUALITY = 60
TICK_S = 1 / 60


@dataclass
class Job:
    version: int
    rung: int
    quality: int      # 0: PNG
    final: bool       # the full-resolution, high-quality frame of a still scene
    camera: dict
    camera_sequence: int
    client_time_ms: float
    playback: spb.PlaybackState | None


class Playback:
    def __init__(self, path_id: str, path: cameras.FlightPath, loop: bool, frame_exact: bool,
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


class Session:
    def __init__(self, service: Service, ws: WebSocket):
        self.service, self.ws, self.config = service, ws, service.config
        self.id = uuid.uuid4().hex[:12]
        self.dataset = None
        self.width = self.height = 0
        self.camera: dict | None = None
        self.camera_sequence, self.client_time_ms = 0, 0.0
        self.moving = False
        self.last_move = 0.0
        self.tf: TransferFunction | None = None
        self.tf_version = 0
        self.step: float | None = None
        self.shading = False
        self.mode = "composite"
        self.target_fps = self.config.target_fps
        self.still_quality = 90
        self.lossless = False
        self.clip: tuple | None = None  # (normal, offset)
        self.version = 0           # bumped by every change of what the picture shows
        self.requested = (-1, -1)  # (version, rung) last asked for
        self.refine: list[int] = []  # rungs still to render for a still scene, final last
        self.finalised = -1        # version whose final frame was asked for
        self.sent_version = -1
        self.in_flight = 0
        self.rung = 0
        self.explored_at = 0.0
        self.stick: dict | None = None
        self.playback: Playback | None = None
        self.frame_sequence = 0
        self.sent_times: list[float] = []
        self.wake = anyio.Event()
        self.unavailable = False
        self.flood_seconds = 0
        self._window_start, self._window_count = time.monotonic(), 0
        self._send_lock = anyio.Lock()
        self._closing = False

    # -- the loops ----------------------------------------------------------------------------

    async def run(self) -> None:
        self.service.sessions.add(self)
        self.service.metrics.sessions.inc()
        try:
            async with anyio.create_task_group() as tg:
                self._tg = tg
                tg.start_soon(self._render_loop)
                tg.start_soon(self._tick_loop)
                await self._receive_loop()
                tg.cancel_scope.cancel()
        finally:
            self.service.sessions.discard(self)
            self.service.metrics.sessions.dec()
            try:
                self.service.metrics.session_fps.remove(self.id)
            except KeyError:
                pass

    async def _receive_loop(self) -> None:
        while not self._closing:
            try:
                message = await self.ws.receive()
            except (WebSocketDisconnect, RuntimeError):
                return
            if message["type"] == "websocket.disconnect":
                return
            within_limit = self._count_message()
            if self.flood_seconds >= 3:
                await self._close_flooded()
                return
            data = message.get("bytes")
            if data is None:
                if within_limit:
                    await self.error(invalid("messages must be binary protobuf ClientMessages"))
                continue
            if len(data) > self.config.max_message_bytes:
                await self.error(ApiError(render.ERROR_CODE_TOO_LARGE,
                                          f"message of {len(data)} bytes exceeds the limit of "
                                          f"{self.config.max_message_bytes}"))
                continue
            m = spb.ClientMessage()
            try:
                m.ParseFromString(data)
            except DecodeError:
                if within_limit:
                    await self.error(invalid("malformed ClientMessage (not a valid protobuf)"))
                continue
            if not within_limit and m.WhichOneof("body") != "camera":
                continue  # beyond the limit only cameras count, and they coalesce (latest wins)
            try:
                await self.handle(m)
            except ApiError as e:
                await self.error(e)
            except Exception:  # a bug: logged, answered, and the session goes on
                log.exception("session %s: internal error on a %s message", self.id, m.WhichOneof("body"))
                await self.error(ApiError(render.ERROR_CODE_INTERNAL, "internal error (logged)"))

    def _count_message(self) -> bool:
        """Floods: beyond flood_messages_per_s in a second, the rest of that second is coalesced
        (cameras replace each other; anything else is dropped); three such seconds in a row
        close the session. False beyond the limit."""
        now = time.monotonic()
        if now - self._window_start >= 1:
            over = self._window_count > self.config.flood_messages_per_s
            self.flood_seconds = self.flood_seconds + 1 if over else 0
            self._window_start, self._window_count = now, 0
            if self.flood_seconds >= 3:
                return False
        self._window_count += 1
        return self._window_count <= self.config.flood_messages_per_s

    async def _close_flooded(self) -> None:
        reason = f"message flood: over {self.config.flood_messages_per_s} messages a second for 3 s"
        await self.error(ApiError(render.ERROR_CODE_RATE_LIMITED, reason))
        self._closing = True
        try:
            await self.ws.close(code=1008, reason=reason)
        except Exception:
            pass

    async def _tick_loop(self) -> None:
        last = time.perf_counter()
        while True:
            await anyio.sleep(TICK_S)
            now = time.perf_counter()
            dt, last = now - last, now
            if self.camera is None:
                continue
            if self.stick and any(self.stick.get(k) for k in
                                  ("yaw", "pitch", "roll", "strafe_x", "strafe_y", "forward")):
                lo, hi = self.dataset.box()
                speed = 0.1 * float(((hi - lo) ** 2).sum() ** 0.5)
                self.set_camera(cameras.fly(self.camera, self.stick, dt, speed), moving=True)
            if self.playback and self.playback.playing and not self.playback.frame_exact:
                self.playback.advance_clock()
                self.set_camera(self.playback.path.at(self.playback.time),
                                moving=self.playback.playing)
                if not self.playback.playing:
                    await self.send(spb.ServerMessage(playback=self.playback.state()))
            if self.moving and now - self.last_move > self.still_after():
                self.moving = False
                self.wake.set()

    def still_after(self) -> float:
        """The pause that counts as having stopped: the configured one, or two frame intervals
        when frames come slower than that (a busy cluster), so that a user still moving is not
        given full-resolution frames between two updates."""
        interval = 2.0 / len(self.sent_times) if self.sent_times else 0.0
        return max(self.config.still_after_s, 2 * interval)

    async def _render_loop(self) -> None:
        while True:
            await self.wake.wait()
            self.wake = anyio.Event()
            while self.in_flight < self.config.in_flight_per_session:
                job = self.next_job()
                if job is None:
                    break
                self.in_flight += 1
                self._tg.start_soon(self._render, job)

    # -- deciding what to render --------------------------------------------------------------

    @property
    def cost_ms(self) -> list[float]:
        """Learnt render time per rung, shared by every session that renders the same kind of
        frame (a new session starts from what the others learnt). 0: not known yet."""
        key = (self.dataset.id, self.width, self.height, self.step, self.shading, self.mode)
        return self.service.rung_costs.setdefault(key, [0.0] * len(LADDER))

    def predicted_ms(self, rung: int) -> float:
        if self.cost_ms[rung]:
            return self.cost_ms[rung]
        known = [(r, c) for r, c in enumerate(self.cost_ms) if c]
        if not known:
            return math.inf  # nothing known: start at the cheapest rung and learn from there
        # Between two learnt rungs: linear in the rays cast (a frame has a fixed cost too).
        # Beyond them: as the nearest, taking half its cost as fixed and half as the rays'.
        w = self._work(rung)
        above = [(self._work(r), c) for r, c in known if self._work(r) > w]
        below = [(self._work(r), c) for r, c in known if self._work(r) < w]
        if above and below:
            (w0, c0), (w1, c1) = max(below), min(above)
            return c0 + (c1 - c0) * (w - w0) / (w1 - w0)
        w0, c0 = min(above) if above else max(below)
        return c0 * (0.5 + 0.5 * w / w0)

    @staticmethod
    def _work(rung: int) -> float:
        scale, level = LADDER[rung]
        return scale * scale * RAY_SHARE[level]

    def choose_rung(self) -> int:
        # The cluster renders one frame at a time for all sessions in turn: to hold its frame
        # rate, each moving session's frame must fit its share of the frame interval.
        budget = 1000 / self.target_fps / max(1, self.service.moving_sessions())
        best = next((r for r in range(len(LADDER)) if self.predicted_ms(r) <= budget), len(LADDER) - 1)
        # Costs beyond the learnt rungs are guesses: now and then, try the next better rung once,
        # if the guess is within twice the budget, to learn its cost.
        now = time.perf_counter()
        if (best > 0 and not self.cost_ms[best - 1] and self.predicted_ms(best - 1) <= 2 * budget
                and now - self.explored_at > 1.0):
            self.explored_at = now
            return best - 1
        return best

    def next_job(self) -> Job | None:
        if self.camera is None or self.tf is None or self.unavailable:
            return None
        pb = self.playback
        if pb and pb.frame_exact and pb.playing:
            if self.in_flight or self.requested[0] == self.version:
                return None
            return self._job(0, self.still_quality_value(), final=True)
        if self.moving:
            if self.requested[0] == self.version:
                return None
            self.rung = self.choose_rung()
            self.refine = []
            return self._job(self.rung, MOVING_QUALITY, final=False)
        # Still: refine in steps once nothing else is out, ending with the final frame.
        if self.finalised == self.version or self.in_flight:
            return None
        if self.requested[0] != self.version or not self.refine:
            start = self.rung if self.requested[0] == self.version else 0
            self.refine = ([start // 2] if start >= 2 else []) + [0]
        rung = self.refine.pop(0)
        final = not self.refine
        if final:
            self.finalised = self.version
        return self._job(rung, self.still_quality_value() if final else 75, final=final)

    def still_quality_value(self) -> int:
        return 0 if self.lossless else self.still_quality

    def _job(self, rung: int, quality: int, final: bool) -> Job:
        self.requested = (self.version, rung)
        return Job(self.version, rung, quality, final, dict(self.camera), self.camera_sequence,
                   self.client_time_ms, self.playback.state() if self.playback else None)

    async def _render(self, job: Job) -> None:
        try:
            await self._render_job(job)
        except Exception:  # a bug: logged, answered, and the session goes on
            log.exception("session %s: internal error rendering a frame", self.id)
            await self.error(ApiError(render.ERROR_CODE_INTERNAL, "internal error (logged)"))
        finally:
            self.in_flight -= 1
            self.wake.set()

    async def _render_job(self, job: Job) -> None:
        t0 = time.perf_counter()
        scale, level = LADDER[job.rung]
        w, h = max(1, round(self.width * scale)), max(1, round(self.height * scale))
        try:
            # Frames in motion sample far bricks from coarser levels where the dataset has them
            # (a brick store); the refined frame at rest is exact.
            settings = self.service.settings(w, h, step=self.step, shading=self.shading,
                                             mode=self.mode, level=level, clip=self.clip,
                                             multiresolution=not job.final)
            frame = await self.service.render(self.dataset, job.camera, settings, self.tf,
                                              png=job.quality == 0, quality=job.quality,
                                              session=self.id, kind="live")
        except ApiError as e:
            if e.code in (render.ERROR_CODE_UNAVAILABLE, render.ERROR_CODE_OVERLOADED):
                if not self.unavailable:
                    await self.error(e)
                self.unavailable = True
                self.requested = (-1, -1)
                self.finalised = -1
                self._tg.start_soon(self._retry_later)
            else:
                await self.error(e)
            return
        t1 = time.perf_counter()
        if self.unavailable:
            self.unavailable = False
        # The cluster's own time on the frame, not the round trip: queueing behind other frames
        # is not a cost of the rung.
        took, c = frame.stats.ms or frame.render_ms, self.cost_ms[job.rung]
        self.cost_ms[job.rung] = took if not c else 0.7 * c + 0.3 * took
        if job.version < self.sent_version:
            return  # a newer picture is already on screen
        self.sent_version = job.version
        self.frame_sequence += 1
        out = spb.Frame(sequence=self.frame_sequence, image=frame.image, format=frame.format,
                        width=frame.width, height=frame.height, resolution_level=level,
                        scale=scale, quality=job.quality, refined=job.final,
                        camera=cameras.to_proto(job.camera), camera_sequence=job.camera_sequence,
                        client_time_ms=job.client_time_ms, render_ms=frame.render_ms)
        out.stats.CopyFrom(frame.stats)
        if job.playback is not None:
            out.playback.CopyFrom(job.playback)
        gateway_ms = (t1 - t0) * 1e3 - frame.render_ms
        t2 = time.perf_counter()
        out.gateway_ms = gateway_ms + (t2 - t1) * 1e3
        await self.send(spb.ServerMessage(frame=out))
        self.service.metrics.overhead.observe(out.gateway_ms / 1e3)
        self.service.last_live_frame = time.time()
        now = time.monotonic()
        self.sent_times = [t for t in self.sent_times if now - t < 2] + [now]
        self.service.metrics.session_fps.labels(self.id).set(len(self.sent_times) / 2)
        pb = self.playback
        if (pb and pb.frame_exact and pb.playing and job.playback is not None and
                job.playback.frame_exact and job.playback.time_s == pb.time):
            self.playback.advance_frame()
            self.set_camera(self.playback.path.at(self.playback.time), moving=False)

    async def _retry_later(self) -> None:
        await anyio.sleep(0.5)
        self.unavailable = False
        self.wake.set()

    # -- changing the scene -------------------------------------------------------------------

    def changed(self) -> None:
        self.version += 1
        self.wake.set()

    def set_camera(self, camera: dict, moving: bool, sequence: int = 0, client_time_ms: float = 0):
        self.camera = camera
        self.camera_sequence, self.client_time_ms = sequence, client_time_ms
        self.moving = moving
        if moving:
            self.last_move = time.perf_counter()
        self.changed()

    async def handle(self, m: spb.ClientMessage) -> None:
        kind = m.WhichOneof("body")
        if kind is None:
            raise invalid("empty ClientMessage")
        if kind == "ping":
            await self.send(spb.ServerMessage(pong=spb.Pong(client_time_ms=m.ping.client_time_ms,
                                                            server_time_ms=time.time() * 1e3)))
            return
        if kind == "hello":
            await self.hello(m.hello)
            return
        if self.dataset is None:
            raise invalid(f"send hello first (got {kind})")
        if kind == "camera":
            camera = cameras.validate(cameras.from_proto(m.camera.camera))
            if self.playback and self.playback.playing:
                self.playback.pause()
                await self.send(spb.ServerMessage(playback=self.playback.state()))
            self.set_camera(camera, m.camera.moving, m.camera.sequence, m.camera.client_time_ms)
        elif kind == "joystick":
            j = m.joystick
            stick = {k: getattr(j, k) for k in ("yaw", "pitch", "roll", "strafe_x", "strafe_y", "forward")}
            if not all(math.isfinite(v) for v in [*stick.values(), j.speed]):
                raise invalid("joystick axes must be finite numbers")
            stick = {k: max(-1.0, min(1.0, v)) for k, v in stick.items()}
            stick["speed"] = j.speed if j.speed > 0 else 0
            self.stick = stick
        elif kind == "viewport":
            self.width, self.height = self.service.check_size(m.viewport.width, m.viewport.height)
            self.changed()
        elif kind == "transfer_function":
            self.set_transfer_function(m.transfer_function)
        elif kind == "settings":
            self.apply_settings(m.settings)
        elif kind == "flight_path":
            await self.flight_path(m.flight_path)

    async def hello(self, h: spb.Hello) -> None:
        ds = self.service.datasets.get(h.dataset)
        self.width, self.height = self.service.check_size(h.width, h.height)
        self.dataset = ds
        self.camera = (cameras.validate(cameras.from_proto(h.camera)) if h.HasField("camera")
                       else cameras.orbit(ds.box(), 30, 20, 2.2))
        self.tf = self.tf or self.service.preset("bone" if "ct" in ds.id.lower() else "grayscale", ds)
        info = spb.SessionInfo(session=self.id, presets=self.service.presets.names,
                               max_width=self.config.max_width, max_height=self.config.max_height,
                               target_fps=self.target_fps, camera=cameras.to_proto(self.camera))
        info.dataset.id, info.dataset.bits, info.dataset.bytes = ds.id, ds.bits, ds.bytes
        info.dataset.dims.extend(ds.dims)
        info.dataset.spacing.extend(ds.spacing)
        await self.send(spb.ServerMessage(session_info=info))
        self.set_camera(self.camera, moving=False)

    def set_transfer_function(self, change: spb.TransferFunctionChange) -> None:
        if change.preset:
            body = tf_proto(self.service.presets.get(change.preset, self.dataset.bits))
        else:
            body = tf_proto(validate_json(tf_json(change.body)))
        self.tf_version += 1
        self.tf = TransferFunction(f"session-{self.id}", self.tf_version, body)
        self.changed()

    def apply_settings(self, s: spb.SessionSettings) -> None:
        if s.HasField("step"):
            self.service.settings(1, 1, step=s.step)  # validates
            self.step = s.step
        if s.HasField("shading"):
            self.shading = s.shading
        if s.mode != render.MODE_UNSPECIFIED:
            if s.mode not in (render.MODE_COMPOSITE, render.MODE_MIP):
                raise invalid(f"unknown mode {s.mode}")
            self.mode = "mip" if s.mode == render.MODE_MIP else "composite"
        if s.HasField("target_fps"):
            if not math.isfinite(s.target_fps) or not 1 <= s.target_fps <= 120:
                raise invalid("target_fps must be between 1 and 120")
            self.target_fps = s.target_fps
        if s.HasField("quality"):
            self.still_quality = self.service.check_quality(s.quality)
        if s.HasField("lossless"):
            self.lossless = s.lossless
        if s.HasField("clip"):
            n = s.clip.normal
            normal, offset = check_clip(([n.x, n.y, n.z], s.clip.offset))
            self.clip = (normal, offset) if any(normal) else None
        self.changed()

    async def flight_path(self, c: spb.FlightPathControl) -> None:
        A = spb.FlightPathControl
        time_s = c.time_s if c.HasField("time_s") else None
        if time_s is not None and not math.isfinite(time_s):
            raise invalid("flight path time must be a finite number")
        if c.fps and not (math.isfinite(c.fps) and 1 <= c.fps <= 240):
            raise invalid("flight path fps must be between 1 and 240")
        if c.speed and not (math.isfinite(c.speed) and 0.01 <= c.speed <= 100):
            raise invalid("flight path speed must be between 0.01 and 100")
        if c.action == A.ACTION_PLAY:
            if c.path or self.playback is None:
                path = self.service_path(c.path)
                self.playback = Playback(c.path, path, c.loop, c.frame_exact, c.fps, c.speed)
            else:
                self.playback.loop, self.playback.frame_exact = c.loop, c.frame_exact
            self.playback.play(time_s)
        elif self.playback is None:
            raise invalid("no flight path is playing")
        elif c.action == A.ACTION_PAUSE:
            self.playback.pause()
        elif c.action == A.ACTION_SEEK:
            if time_s is None:
                raise invalid("seek needs time_s")
            self.playback.seek(time_s)
        elif c.action == A.ACTION_STOP:
            self.playback.pause()
            await self.send(spb.ServerMessage(playback=self.playback.state()))
            self.playback = None
            self.set_camera(self.camera, moving=False)
            return
        else:
            raise invalid("flight path action must be play, pause, seek or stop")
        await self.send(spb.ServerMessage(playback=self.playback.state()))
        self.set_camera(self.playback.path.at(self.playback.time),
                        moving=self.playback.playing and not self.playback.frame_exact)

    def service_path(self, path_id: str) -> cameras.FlightPath:
        return cameras.FlightPath(flightpaths.resolve(self.service, path_id, self.dataset))

    # -- sending ------------------------------------------------------------------------------

    async def send(self, m: spb.ServerMessage) -> None:
        data = m.SerializeToString()
        async with self._send_lock:
            try:
                await self.ws.send_bytes(data)
            except Exception:
                self._closing = True

    async def error(self, e: ApiError) -> None:
        self.service.metrics.errors.labels(render.ErrorCode.Name(e.code)).inc()
        await self.send(spb.ServerMessage(error=e.proto()))
