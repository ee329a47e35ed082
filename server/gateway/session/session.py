"""A live session: one browser tab on the WebSocket at /ws.

Three loops run together: receiving client messages, a 60 Hz tick (joystick flying, flight-path
playback, noticing that the user stopped moving), and rendering. Rendering is latest-wins: the
session keeps one current scene (scene.py) and asks the cluster for it whenever fewer than
`in_flight_per_session` frames are out (planner.py), so a stale camera is never queued and a slow
client simply gets fewer frames.

A connection whose first message is Watch instead of Hello watches another session (share.py):
it renders nothing, and is sent the frames of the session it watches.
"""
from __future__ import annotations

import logging
import time
import uuid
from dataclasses import replace

import anyio
from google.protobuf.message import DecodeError
from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import cameras
from ..errors import ApiError, invalid
from ..protocol import render, session as spb
from ..service import Service
from .flood import FloodGuard
from .planner import FrameOrder, Planner
from .playback import Playback, control
from .quality import judge
from .scene import Scene
from .share import Share, Watcher, share_control, watch

log = logging.getLogger("rendasunder.gateway")

TICK_S = 1 / 60
UNAVAILABLE = (render.ERROR_CODE_UNAVAILABLE, render.ERROR_CODE_OVERLOADED)


class Session:
    def __init__(self, service: Service, ws: WebSocket):
        self.service, self.ws, self.config = service, ws, service.config
        self.id = uuid.uuid4().hex[:12]
        self.wake = anyio.Event()
        self.scene = Scene(service, self.id, on_change=lambda: self.wake.set())
        self.planner = Planner(service, self.scene)
        self.flood = FloodGuard(self.config.flood_messages_per_s, time.monotonic())
        self.stick: cameras.Stick | None = None
        self.playback: Playback | None = None
        self.in_flight = 0
        self.accumulating = 0  # of the frames in flight, accumulations (they yield)
        self.sent_version = -1
        self.frame_sequence = 0
        self.sent_times: list[float] = []  # time.monotonic() of the frames sent in the last 2 s
        self.share: Share | None = None      # this session, shared with watchers
        self.watcher: Watcher | None = None  # this connection watches another session
        self.last_frame = b""  # the last frame sent, serialised: a new watcher's first picture
        self._send_lock = anyio.Lock()
        self._closing = False
        self._ticking = False
        self._judging = False  # a moving frame is being judged against its still frame

    @property
    def moving(self) -> bool:
        return self.scene.moving

    # -- the loops ----------------------------------------------------------------------------

    async def run(self) -> None:
        self.service.sessions.add(self)
        self.service.metrics.sessions.inc()
        try:
            async with anyio.create_task_group() as tg:
                self._tg = tg
                tg.start_soon(self._render_loop)
                await self._receive_loop()
                tg.cancel_scope.cancel()
        finally:
            with anyio.CancelScope(shield=True), anyio.move_on_after(2):
                if self.share:
                    self.share.end("the shared session has ended")
                if self.watcher:
                    await self.watcher.share.leave(self.watcher)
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
            within_limit = self.flood.count(time.monotonic())
            if self.flood.closing:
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

    async def _close_flooded(self) -> None:
        reason = self.flood.reason()
        await self.error(ApiError(render.ERROR_CODE_RATE_LIMITED, reason))
        await self.close(1008, reason)

    async def _tick_loop(self) -> None:
        scene = self.scene
        last = time.perf_counter()
        while True:
            await anyio.sleep(TICK_S)
            now = time.perf_counter()
            dt, last = now - last, now
            if scene.camera is None:
                continue
            if self.stick and not self.stick.idle:
                lo, hi = scene.dataset.box()
                speed = 0.1 * float(((hi - lo) ** 2).sum() ** 0.5)
                scene.set_camera(cameras.fly(scene.camera, self.stick, dt, speed), moving=True)
            pb = self.playback
            if pb and pb.playing and not pb.frame_exact:
                pb.advance_clock()
                scene.set_camera(pb.path.at(pb.time), moving=pb.playing)
                if not pb.playing:
                    await self.send(spb.ServerMessage(playback=pb.state()))
            if scene.moving and now - scene.last_move > self.still_after():
                scene.moving = False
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
            # An accumulation in flight leaves room for a moving frame: the cluster ends it at
            # the end of its current jittered frame (yields) and renders the moving frame next,
            # rather than the user waiting for all of it (1 s at 1920x1080).
            while self.in_flight - self.accumulating < self.config.in_flight_per_session:
                order = self.planner.next(self.in_flight, self.playback)
                if order is None:
                    break
                self.in_flight += 1
                self.accumulating += order.accumulate > 1
                self._tg.start_soon(self._render, order)

    # -- rendering ----------------------------------------------------------------------------

    async def _render(self, order: FrameOrder) -> None:
        try:
            await self._render_order(order)
        except Exception:  # a bug: logged, answered, and the session goes on
            log.exception("session %s: internal error rendering a frame", self.id)
            await self.error(ApiError(render.ERROR_CODE_INTERNAL, "internal error (logged)"))
        finally:
            self.in_flight -= 1
            self.accumulating -= order.accumulate > 1
            self.wake.set()

    async def _render_order(self, order: FrameOrder) -> None:
        t0 = time.perf_counter()
        scene = self.scene
        while True:
            try:
                settings = self.planner.settings(order)
                frame = await self.service.render(scene.dataset, order.camera, settings, scene.tf,
                                                  png=order.quality == 0, quality=order.quality,
                                                  session=self.id, kind="live",
                                                  accumulate=order.accumulate,
                                                  yields=order.accumulate > 1)
                break
            except ApiError as e:
                if e.code in UNAVAILABLE:
                    if not self.planner.unavailable:
                        await self.error(e)
                    self.planner.pause()
                    self._tg.start_soon(self._retry_later)
                elif e.code == render.ERROR_CODE_TOO_LARGE and order.accumulate > 1:
                    # The mean of several frames of a large viewport can pass the cluster's
                    # sample limit: the mean of half as many, down to the full frame before it,
                    # which is on screen already.
                    order = replace(order, accumulate=order.accumulate // 2)
                    log.info("session %s: accumulating %d frames (%s)", self.id, order.accumulate, e)
                    if order.accumulate > 1:
                        continue
                else:
                    await self.error(e)
                return
        t1 = time.perf_counter()
        self.planner.resume()
        self.planner.learn(order, frame, (t1 - t0) * 1e3)
        if order.version < self.sent_version:
            return  # a newer picture is already on screen
        if order.final and order.version < scene.version and order.playback is None:
            return  # a still frame of a scene that has changed since: its frames are coming
        self.sent_version = order.version
        self.frame_sequence += 1
        out = order.message(frame, self.frame_sequence)
        out.gateway_ms = (t1 - t0) * 1e3 - frame.render_ms + (time.perf_counter() - t1) * 1e3
        self.last_frame = spb.ServerMessage(frame=out).SerializeToString()  # once, for all
        if self.share:
            self.share.broadcast(self.last_frame)
        await self.send_bytes(self.last_frame)
        pair = self.planner.probe.pair(order.camera, order.rung, order.final, order.accumulate, frame)
        if pair and not self._judging:
            self._judging = True
            self._tg.start_soon(self._learn_quality, order, *pair)
        self.service.metrics.overhead.observe(out.gateway_ms / 1e3)
        self.service.last_live_frame = time.time()
        now = time.monotonic()
        self.sent_times = [t for t in self.sent_times if now - t < 2] + [now]
        self.service.metrics.session_fps.labels(self.id).set(len(self.sent_times) / 2)
        pb = self.playback
        if (pb and pb.frame_exact and pb.playing and order.playback is not None and
                order.playback.frame_exact and order.playback.time_s == pb.time):
            pb.advance_frame()
            scene.set_camera(pb.path.at(pb.time), moving=False)

    async def _learn_quality(self, order: FrameOrder, rung: int, moving: bytes, still: bytes) -> None:
        """What the moving frame of `rung` looked like against the still frame (quality.py)."""
        try:
            order.costs.learn_quality(rung, await anyio.to_thread.run_sync(judge, moving, still))
            self.service.metrics.rung_psnr.labels(self.scene.dataset.id, str(rung)).set(
                order.costs.quality_db[rung])
        except Exception as e:  # an image that does not decode teaches nothing
            log.warning("session %s: a moving frame could not be judged: %s", self.id, e)
        finally:
            self._judging = False

    async def _retry_later(self) -> None:
        await anyio.sleep(0.5)
        self.planner.resume()
        self.wake.set()

    # -- client messages ----------------------------------------------------------------------

    async def handle(self, m: spb.ClientMessage) -> None:
        kind = m.WhichOneof("body")
        if kind is None:
            raise invalid("empty ClientMessage")
        if kind == "ping":
            await self.send(spb.ServerMessage(pong=spb.Pong(client_time_ms=m.ping.client_time_ms,
                                                            server_time_ms=time.time() * 1e3)))
            return
        if self.watcher:
            await self.watcher.handle(m)
            return
        if kind == "watch":
            self.watcher = await watch(self, m.watch.token)
            self._tg.start_soon(self.watcher.send_loop)
            return
        if kind == "hello":
            await self.hello(m.hello)
            return
        if self.scene.dataset is None:
            raise invalid(f"send hello first (got {kind})")
        if kind == "share":
            await share_control(self, m.share)
        elif kind == "camera":
            camera = cameras.validate(cameras.from_proto(m.camera.camera))
            if self.playback and self.playback.playing:
                self.playback.pause()
                await self.send(spb.ServerMessage(playback=self.playback.state()))
            self.scene.set_camera(camera, m.camera.moving, m.camera.sequence, m.camera.client_time_ms)
        elif kind == "joystick":
            self.stick = cameras.Stick.from_proto(m.joystick)
        elif kind == "viewport":
            self.scene.set_viewport(m.viewport.width, m.viewport.height)
        elif kind == "transfer_function":
            self.scene.set_transfer_function(m.transfer_function)
        elif kind == "settings":
            self.scene.apply(m.settings)
        elif kind == "flight_path":
            await self.flight_path(m.flight_path)

    async def hello(self, h: spb.Hello) -> None:
        ds = self.service.datasets.get(h.dataset)
        width, height = self.service.check_size(h.width, h.height)
        camera = (cameras.validate(cameras.from_proto(h.camera)) if h.HasField("camera")
                  else ds.default_camera(self.service.core.orbit))
        self.scene.start(ds, width, height)
        if not self._ticking:  # only a driver flies and plays: a watcher never ticks
            self._ticking = True
            self._tg.start_soon(self._tick_loop)
        await self.send(spb.ServerMessage(session_info=self.info(camera)))
        self.scene.set_camera(camera, moving=False)
        if self.share:
            self.share.restarted()

    def info(self, camera: cameras.Camera, watching=False) -> spb.SessionInfo:
        ds = self.scene.dataset
        info = spb.SessionInfo(session=self.id, presets=self.service.presets.names,
                               max_width=self.config.max_width, max_height=self.config.max_height,
                               target_fps=self.scene.target_fps, camera=cameras.to_proto(camera),
                               watching=watching)
        info.dataset.id, info.dataset.bits, info.dataset.bytes = ds.id, ds.bits, ds.bytes
        info.dataset.dims.extend(ds.dims)
        info.dataset.spacing.extend(ds.spacing)
        return info

    async def flight_path(self, c: spb.FlightPathControl) -> None:
        def path(pid: str) -> cameras.FlightPath:
            return cameras.FlightPath(self.service.flightpaths.resolve(pid, self.scene.dataset))

        pb = control(self.playback, c, path)
        stop = c.action == spb.FlightPathControl.ACTION_STOP
        self.playback = None if stop else pb
        await self.send(spb.ServerMessage(playback=pb.state()))
        if stop:
            self.scene.set_camera(self.scene.camera, moving=False)
        else:
            self.scene.set_camera(pb.path.at(pb.time), moving=pb.playing and not pb.frame_exact)

    # -- sending ------------------------------------------------------------------------------

    async def send(self, m: spb.ServerMessage) -> None:
        await self.send_bytes(m.SerializeToString())

    async def send_bytes(self, data: bytes) -> None:
        async with self._send_lock:
            try:
                await self.ws.send_bytes(data)
            except Exception:
                self._closing = True

    async def close(self, code: int, reason: str) -> None:
        self._closing = True
        try:
            await self.ws.close(code=code, reason=reason)
        except Exception:
            pass

    async def error(self, e: ApiError) -> None:
        self.service.metrics.errors.labels(render.ErrorCode.Name(e.code)).inc()
        await self.send(spb.ServerMessage(error=e.proto()))

