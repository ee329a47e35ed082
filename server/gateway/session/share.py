"""Watching a live session: a driver shares its session (ShareControl) and gets the token of a
watch link; whoever opens the link sends Watch with it and is sent the driver's frames.

Each frame is rendered and serialised once (session.py), and the same bytes go to the driver and
to every watcher. A watcher has its own sender task and a queue of at most WATCHER_QUEUE frames:
a watcher that falls behind loses its oldest frames (the newest always gets through, so a still
scene's last frame arrives), and the driver never waits for it. A watcher steers the driver's
session only if the driver allows it (allow_takeover); otherwise its camera, joystick, transfer
function, settings and flight-path messages are refused with ERROR_CODE_CONFLICT.

The watchers of a session are on the gateway that runs it: behind several replicas, a watch link
works only where the driver's connection is (deploy/README.md).
"""
from __future__ import annotations

import logging
import secrets
from collections import deque
from typing import TYPE_CHECKING

import anyio

from ..errors import ApiError, invalid
from ..protocol import render, session as spb

if TYPE_CHECKING:
    from .session import Session

log = logging.getLogger("rendasunder.gateway")

MAX_WATCHERS = 32   # of one session; each holds a connection, a task and WATCHER_QUEUE frames
WATCHER_QUEUE = 2   # frames waiting for a watcher; beyond, the oldest is dropped
STEERING = ("camera", "joystick", "transfer_function", "settings", "flight_path")


class Share:
    """A driver's session, shared: the token of its watch link and its watchers."""

    def __init__(self, driver: Session):
        self.driver = driver
        self.token = secrets.token_urlsafe(24)
        self.allow_takeover = False
        self.watchers: set[Watcher] = set()
        self.dropped = 0  # frames dropped for watchers that fell behind, over the share's life

    def state(self) -> spb.ShareState:
        return spb.ShareState(token=self.token, watchers=len(self.watchers),
                              allow_takeover=self.allow_takeover, max_watchers=MAX_WATCHERS)

    def broadcast(self, data: bytes) -> None:
        """A frame's bytes to every watcher's queue: never waits."""
        for w in self.watchers:
            w.push(data)

    async def announce(self) -> None:
        """The share's state to the driver and (queued, latest wins) to the watchers."""
        data = spb.ServerMessage(share=self.state()).SerializeToString()
        for w in self.watchers:
            w.push_state(data)
        await self.driver.send_bytes(data)

    async def join(self, watcher: Session) -> Watcher:
        if len(self.watchers) >= MAX_WATCHERS:
            raise ApiError(render.ERROR_CODE_OVERLOADED,
                           f"the session has {MAX_WATCHERS} watchers, the most there may be: "
                           "try again later")
        w = Watcher(watcher, self)
        info = self.driver.info(self.driver.scene.camera, watching=True)
        await watcher.send(spb.ServerMessage(session_info=info))
        self.watchers.add(w)
        if self.driver.last_frame:
            w.push(self.driver.last_frame)
        log.info("session %s: watcher %s joined (%d watching)", self.driver.id, watcher.id,
                 len(self.watchers))
        await self.announce()
        return w

    def restarted(self) -> None:
        """The driver said Hello again (another dataset, perhaps): the watchers are told."""
        info = self.driver.info(self.driver.scene.camera, watching=True)
        data = spb.ServerMessage(session_info=info).SerializeToString()
        for w in self.watchers:
            w.push_state(data, info=True)

    async def leave(self, w: Watcher) -> None:
        self.dropped += w.dropped
        if w in self.watchers:
            self.watchers.discard(w)
            await self.announce()

    def end(self, reason: str) -> None:
        """Lets every watcher go, telling each why; the token stops working."""
        self.driver.service.shares.pop(self.token, None)
        for w in self.watchers:
            w.end(reason)
        self.watchers.clear()


async def share_control(driver: Session, c: spb.ShareControl) -> None:
    """Shares the driver's session (a token, kept while it is shared) or stops sharing it."""
    if c.share:
        if driver.share is None:
            driver.share = Share(driver)
            driver.service.shares[driver.share.token] = driver.share
        driver.share.allow_takeover = c.allow_takeover
        await driver.share.announce()
    elif driver.share:
        driver.share.end("the driver stopped sharing the session")
        driver.share = None
        await driver.send(spb.ServerMessage(share=spb.ShareState()))


async def watch(session: Session, token: str) -> Watcher:
    """Makes `session` (a connection that has said no Hello) a watcher of the session shared
    with `token`."""
    if session.scene.dataset is not None:
        raise invalid("this connection already drives a session: open another to watch")
    share = session.service.shares.get(token) if isinstance(token, str) else None
    if share is None or share.driver is session:
        raise ApiError(render.ERROR_CODE_NOT_FOUND,
                       "no live session is shared with this watch token: it has ended, or the "
                       "link is wrong")
    return await share.join(session)


class Watcher:
    """One watching connection (a Session that sent Watch): its queue and its sender."""

    def __init__(self, session: Session, share: Share):
        self.session, self.share = session, share
        self.frames: deque[bytes] = deque(maxlen=WATCHER_QUEUE)
        self.info: bytes | None = None   # the session's new SessionInfo, not yet sent
        self.state: bytes | None = None  # the share's latest state, not yet sent
        self.ending: bytes | None = None  # the error that lets it go
        self.dropped = 0
        self._ready = anyio.Event()

    def push(self, frame: bytes) -> None:
        if len(self.frames) == WATCHER_QUEUE:
            self.dropped += 1
        self.frames.append(frame)
        self._ready.set()

    def push_state(self, data: bytes, info=False) -> None:
        """A SessionInfo (`info`) or ShareState: only the latest of each waits."""
        if info:
            self.info = data
        else:
            self.state = data
        self._ready.set()

    def end(self, reason: str) -> None:
        e = ApiError(render.ERROR_CODE_NOT_FOUND, reason)
        self.ending = spb.ServerMessage(error=e.proto()).SerializeToString()
        self._ready.set()

    async def send_loop(self) -> None:
        """Sends what is queued, a new SessionInfo and the share's state first; after `end`, the
        reason, then closes."""
        while True:
            await self._ready.wait()
            self._ready = anyio.Event()
            while self.info or self.state or self.frames:
                if self.info:
                    data, self.info = self.info, None
                elif self.state:
                    data, self.state = self.state, None
                else:
                    data = self.frames.popleft()
                await self.session.send_bytes(data)
            if self.ending:
                await self.session.send_bytes(self.ending)
                await self.session.close(1000, "the shared session has ended")
                return

    async def handle(self, m: spb.ClientMessage) -> None:
        kind = m.WhichOneof("body")
        if kind in STEERING:
            if not self.share.allow_takeover:
                raise ApiError(render.ERROR_CODE_CONFLICT,
                               f"this connection watches a shared session, and its driver has not "
                               f"allowed watchers to take over: {kind} refused")
            await self.share.driver.handle(m)
        elif kind in ("hello", "watch"):
            raise invalid("this connection already watches a session: open another for a new one")
        elif kind == "share":
            raise ApiError(render.ERROR_CODE_CONFLICT, "only the driver shares its session")
        elif kind == "viewport":
            raise invalid("a watcher is sent the driver's frames at the driver's size: viewport "
                          "messages are not taken")
        else:
            raise invalid(f"a watcher does not send {kind}")
