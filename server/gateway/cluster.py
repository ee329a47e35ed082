"""The gateway's connection to the render cluster's coordinator: FrameRequest out, FrameResult in.

One DEALER socket for the whole gateway; a receiving task hands each FrameResult to the request
waiting for it. Transfer functions go by (id, version): the body is sent the first time a
version is used on this connection (of the last SENT_TRANSFER_FUNCTIONS used), and again when the
coordinator answers that it does not know it (it restarted, or forgot it). A socket monitor
tells whether the coordinator is connected, so requests fail at once while it is down instead of
queueing for it.
"""
from __future__ import annotations

import asyncio
import os
import logging
import math
import time

import zmq
import zmq.asyncio
from zmq.utils.monitor import parse_monitor_message

from .domain import Frame, TransferFunction
from .errors import ApiError
from .lru import LruDict
from .protocol import render

log = logging.getLogger("rendasunder.gateway")

SENT_TRANSFER_FUNCTIONS = 1024  # as many as the coordinator keeps (TransferFunctionCache)
# The codes the coordinator answers a frame with (server/cluster/messages.h); the others are the
# gateway's own, for its clients.
CLUSTER_ERRORS = frozenset({
    render.ERROR_CODE_INVALID_REQUEST, render.ERROR_CODE_UNKNOWN_DATASET,
    render.ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION, render.ERROR_CODE_OVERLOADED,
    render.ERROR_CODE_UNAVAILABLE, render.ERROR_CODE_INTERNAL, render.ERROR_CODE_TOO_LARGE,
    render.ERROR_CODE_DEADLINE_EXCEEDED})
MAGIC = {render.IMAGE_FORMAT_JPEG: b"\xff\xd8\xff", render.IMAGE_FORMAT_PNG: b"\x89PNG\r\n\x1a\n"}
MAX_ERROR_MESSAGE = 1000  # characters of the coordinator's error message passed on


def load_curve_key(path: str) -> tuple[bytes, bytes]:
    """The cluster key file rendasunder-keygen writes: (public, secret), Z85. Like ssh, and the
    cluster's processes, it refuses a key file that others can read."""
    if os.stat(path).st_mode & 0o077:
        raise ValueError(f"the cluster key {path} can be read by others: chmod 600 it")
    keys = {}
    for line in open(path).read().splitlines():
        name, _, value = line.partition("=")
        if name in ("public", "secret"):
            keys[name] = value.strip().encode()
    if set(keys) != {"public", "secret"} or not all(len(v) == 40 for v in keys.values()):
        raise ValueError(f"{path} is not a cluster key (make one with rendasunder-keygen)")
    if zmq.curve_public(keys["secret"]) != keys["public"]:
        raise ValueError(f"{path}: the public key does not belong to the secret key")
    return keys["public"], keys["secret"]


class Cluster:
    def __init__(self, endpoint: str, timeout_s: float = 10.0, curve_key: str = ""):
        self.endpoint = endpoint
        self.curve = load_curve_key(curve_key) if curve_key else None
        self.timeout_s = timeout_s
        self.connected = False  # the coordinator's socket is up (the monitor says)
        self._ctx = zmq.asyncio.Context()
        self._socket: zmq.asyncio.Socket | None = None
        self._waiting: dict[int, asyncio.Future] = {}
        # The (id, version)s whose bodies this connection has sent. Every session's edit and every
        # snapshot's own points make a new one, so only the most recent are kept: a body that is
        # forgotten is only sent again.
        self._sent_tfs: LruDict[tuple[str, int], bool] = LruDict(SENT_TRANSFER_FUNCTIONS)
        self._next_id = 0
        self._tasks: list[asyncio.Task] = []

    async def start(self) -> None:
        s = self._ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.IMMEDIATE, 1)   # no queueing for a coordinator that is not there
        s.setsockopt(zmq.RECONNECT_IVL, 100)
        s.setsockopt(zmq.RECONNECT_IVL_MAX, 1000)
        s.setsockopt(zmq.MAXMSGSIZE, 256 << 20)
        if self.curve:  # the cluster's CURVE key: encrypted, and let in
            public, secret = self.curve
            s.curve_serverkey, s.curve_publickey, s.curve_secretkey = public, public, secret
        self._monitor = s.get_monitor_socket(zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED)
        s.connect(self.endpoint)
        self._socket = s
        self._tasks = [asyncio.create_task(self._receive()),
                       asyncio.create_task(self._watch(self._monitor))]

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass
        if self._socket is not None:
            self._socket.disable_monitor()
            self._monitor.close(0)
            self._socket.close(0)
        self._ctx.destroy(linger=0)

    async def render(self, dataset: str, camera: render.Camera, settings: render.RenderSettings,
                     tf: TransferFunction, *, png: bool = False, quality: int = 0,
                     session: str = "", timeout_s: float | None = None, accumulate: int = 1,
                     yields: bool = False) -> Frame:
        """One frame from the cluster, or an ApiError (UNAVAILABLE when the cluster is down).
        `yields`: an accumulation that ends early, with the frames it has, once the same session
        asks for another frame."""
        timeout_s = timeout_s or self.timeout_s
        for attempt in range(2):
            key = (tf.id, tf.version)
            # The cluster drops the frame when this gateway stops waiting for it.
            request = render.FrameRequest(
                request_id=self._new_id(), dataset=dataset, camera=camera, settings=settings,
                format=render.IMAGE_FORMAT_PNG if png else render.IMAGE_FORMAT_JPEG,
                jpeg_quality=quality, session=session, timeout_ms=timeout_s * 1e3,
                accumulate=accumulate, yields=yields)
            request.transfer_function.id = tf.id
            request.transfer_function.version = tf.version
            if key not in self._sent_tfs:
                request.transfer_function.body.CopyFrom(tf.body)
            result, ms = await self._exchange(request, timeout_s)
            problem = malformed(request, result)
            if problem:
                log.warning("refused the coordinator's reply to request %d: %s", request.request_id, problem)
                raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                               f"the render cluster sent a malformed reply ({problem})")
            if result.HasField("error"):
                if (result.error.code == render.ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION and attempt == 0):
                    self._sent_tfs.pop(key)
                    continue
                code = result.error.code
                raise ApiError(code, result.error.message[:MAX_ERROR_MESSAGE] or
                               f"the render cluster refused the frame ({render.ErrorCode.Name(code)})")
            self._sent_tfs[key] = True
            return Frame(result.image, result.format, result.width, result.height, result.stats, ms)
        raise AssertionError("unreachable")

    # ------------------------------------------------------------------------------------------

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    async def _exchange(self, request: render.FrameRequest,
                        timeout_s: float) -> tuple[render.FrameResult, float]:
        if not self.connected:
            raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                           f"the render cluster at {self.endpoint} is not reachable")
        future = asyncio.get_running_loop().create_future()
        self._waiting[request.request_id] = future
        t0 = time.perf_counter()
        try:
            try:
                await self._socket.send(request.SerializeToString(), flags=zmq.NOBLOCK)
            except zmq.Again:
                raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                               f"the render cluster at {self.endpoint} is not reachable")
            try:
                async with asyncio.timeout(timeout_s):  # not wait_for: see jobs.py
                    result = await future
            except TimeoutError:
                raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                               f"the render cluster did not answer within {timeout_s:g} s")
            return result, (time.perf_counter() - t0) * 1e3
        finally:
            self._waiting.pop(request.request_id, None)

    async def _receive(self) -> None:
        while True:
            data = await self._socket.recv()
            result = render.FrameResult()
            try:
                result.ParseFromString(data)
            except Exception:
                log.warning("dropped a malformed reply from the coordinator (%d bytes)", len(data))
                continue
            future = self._waiting.get(result.request_id)
            if future is not None and not future.done():
                future.set_result(result)

    async def _watch(self, monitor) -> None:
        while True:
            event = parse_monitor_message(await monitor.recv_multipart())
            if event["event"] == zmq.EVENT_CONNECTED:
                self.connected = True
                log.info("connected to the render cluster at %s", self.endpoint)
            elif event["event"] == zmq.EVENT_DISCONNECTED:
                self.connected = False
                self._sent_tfs.clear()  # a new coordinator knows none of them
                log.warning("lost the render cluster at %s", self.endpoint)
                # Whatever was in flight will not come back: fail it now, not at its timeout.
                for future in list(self._waiting.values()):
                    if not future.done():
                        future.set_exception(ApiError(render.ERROR_CODE_UNAVAILABLE,
                                                      "the render cluster went away mid-frame"))


def malformed(request: render.FrameRequest, result: render.FrameResult) -> str | None:
    """Why a reply cannot answer `request`, or None. Whoever reaches the coordinator's address
    can answer in its place (without CURVE), so what the gateway passes on to its clients or
    computes with is checked: an error code the cluster sends, an image in the format and size
    asked for, and figures that are finite and not negative."""
    if result.HasField("error"):
        code = result.error.code
        return None if code in CLUSTER_ERRORS else f"error code {code}, which the cluster does not send"
    if result.format != request.format or not result.image.startswith(MAGIC[request.format]):
        return f"not the {render.ImageFormat.Name(request.format)} image asked for"
    size, asked = (result.width, result.height), (request.settings.width, request.settings.height)
    if size != asked:
        return f"a {size[0]}x{size[1]} image for a {asked[0]}x{asked[1]} frame"
    s = result.stats
    if not (math.isfinite(s.ms) and s.ms >= 0) or s.tile_bytes < 0 or s.brick_bytes < 0:
        return "frame statistics that are not finite, non-negative figures"
    return None
