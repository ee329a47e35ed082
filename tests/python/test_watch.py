"""Watching a live session (session/share.py): the watch protocol in this process with a fake
cluster (gateway_inprocess.py), and a watcher that stops reading, over real sockets and a real
cluster (gateway_served.py), which must not slow the driver."""
from __future__ import annotations

import socket
import sys
import time

import pytest

from gateway_harness import ROOT, Live, camera, rpb, spb
from gateway_inprocess import gateway

sys.path.insert(0, str(ROOT / "server"))
from gateway.session import share as share_module  # noqa: E402
from gateway.session.share import WATCHER_QUEUE, Watcher  # noqa: E402

CAMERA = camera((30, 20, 40), (5, 5, 5), (0, 0, 1))
OTHER = camera((-30, 20, 40), (5, 5, 5), (0, 0, 1))


def message(ws) -> spb.ServerMessage:
    return spb.ServerMessage.FromString(ws.receive_bytes())


def until(ws, kind, accept=lambda m: True):
    """The next message of a kind that `accept` takes, and its bytes, skipping the others."""
    for _ in range(200):
        data = ws.receive_bytes()
        m = spb.ServerMessage.FromString(data)
        if m.WhichOneof("body") == kind and accept(getattr(m, kind)):
            return getattr(m, kind), data
    raise AssertionError(f"no {kind} in 200 messages")


def send(ws, **body):
    ws.send_bytes(spb.ClientMessage(**body).SerializeToString())


def refined(ws):
    return until(ws, "frame", lambda f: f.refined)


def drive(ws, allow_takeover=False) -> str:
    """A driver's session, shared: the watch token."""
    send(ws, hello=spb.Hello(dataset="ct", width=64, height=48, camera=CAMERA))
    until(ws, "session_info")
    refined(ws)
    send(ws, share=spb.ShareControl(share=True, allow_takeover=allow_takeover))
    state, _ = until(ws, "share")
    assert len(state.token) >= 32 and state.watchers == 0
    return state.token


def watch(ws, token):
    send(ws, watch=spb.Watch(token=token))
    return until(ws, "session_info")[0]


@pytest.fixture
def app(tmp_path):
    with gateway(tmp_path) as (client, cluster):
        yield client, cluster


def test_a_watcher_gets_the_drivers_frame_bytes_without_another_render(app):
    client, cluster = app
    with client.websocket_connect("/ws") as driver, client.websocket_connect("/ws") as watcher:
        token = drive(driver)
        info = watch(watcher, token)
        assert info.watching and info.dataset.id == "ct" and info.camera.eye.x == 30
        joined, _ = until(driver, "share")
        assert joined.watchers == 1 and joined.token == token
        assert until(watcher, "share")[0].watchers == 1
        until(watcher, "frame", lambda f: f.refined)  # the picture on screen when it joined
        renders = len(cluster.requests)
        send(driver, camera=spb.CameraUpdate(camera=OTHER, moving=False, sequence=7))
        frame, sent = refined(driver)
        _, seen = refined(watcher)
        assert seen == sent and frame.camera.eye.x == -30  # the same bytes
        assert len(cluster.requests) - renders <= 3  # the driver's refinement steps, no more


def test_a_watcher_steers_only_if_the_driver_allows_it(app):
    client, _ = app
    with client.websocket_connect("/ws") as driver, client.websocket_connect("/ws") as watcher:
        token = drive(driver)
        watch(watcher, token)
        for body in ({"camera": spb.CameraUpdate(camera=OTHER)},
                     {"transfer_function": spb.TransferFunctionChange(preset="hot")},
                     {"settings": spb.SessionSettings(shading=True)},
                     {"joystick": spb.Joystick(forward=1)}):
            send(watcher, **body)
            e, _ = until(watcher, "error")
            assert e.code == rpb.ERROR_CODE_CONFLICT and "not allowed watchers to take over" in e.message
        for body, says in (({"viewport": spb.Viewport(width=8, height=8)}, "viewport"),
                           ({"hello": spb.Hello(dataset="ct", width=8, height=8)}, "already watches"),
                           ({"share": spb.ShareControl(share=True)}, "only the driver")):
            send(watcher, **body)
            assert says in until(watcher, "error")[0].message
        send(driver, share=spb.ShareControl(share=True, allow_takeover=True))
        state, _ = until(watcher, "share", lambda s: s.allow_takeover)
        assert state.token == token  # sharing again keeps the link
        send(watcher, camera=spb.CameraUpdate(camera=OTHER, moving=False, sequence=3))
        frame, _ = until(driver, "frame", lambda f: f.refined and f.camera.eye.x == -30)
        assert frame.camera_sequence == 3


def test_a_bad_token_is_refused(app):
    client, _ = app
    with client.websocket_connect("/ws") as driver, client.websocket_connect("/ws") as watcher:
        token = drive(driver)
        for bad in ("", "nope", token[:-1], token + "x", "A" * 10_000):
            send(watcher, watch=spb.Watch(token=bad))
            e, _ = until(watcher, "error")
            assert e.code == rpb.ERROR_CODE_NOT_FOUND and "no live session is shared" in e.message
        send(driver, watch=spb.Watch(token=token))  # a driver cannot become a watcher
        assert "already drives" in until(driver, "error")[0].message
        send(driver, share=spb.ShareControl(share=False))
        assert until(driver, "share")[0].token == ""
        send(watcher, watch=spb.Watch(token=token))  # no longer shared
        assert until(watcher, "error")[0].code == rpb.ERROR_CODE_NOT_FOUND


def test_sharing_needs_a_session_first(app):
    client, _ = app
    with client.websocket_connect("/ws") as ws:
        send(ws, share=spb.ShareControl(share=True))
        e, _ = until(ws, "error")
        assert e.code == rpb.ERROR_CODE_INVALID_REQUEST and "send hello first" in e.message


def test_watchers_beyond_the_limit_are_told_to_try_again_later(app, monkeypatch):
    monkeypatch.setattr(share_module, "MAX_WATCHERS", 2)
    client, _ = app
    with client.websocket_connect("/ws") as driver, client.websocket_connect("/ws") as one, \
            client.websocket_connect("/ws") as two, client.websocket_connect("/ws") as three:
        token = drive(driver)
        watch(one, token)
        watch(two, token)
        send(three, watch=spb.Watch(token=token))
        e, _ = until(three, "error")
        assert e.code == rpb.ERROR_CODE_OVERLOADED and "2 watchers" in e.message
        assert until(driver, "share", lambda s: s.watchers == 2)[0].max_watchers == 2
        one.close()
        assert until(driver, "share", lambda s: s.watchers == 1)
        assert watch(three, token).watching  # room again


def test_watchers_are_let_go_when_the_driver_leaves(app):
    client, _ = app
    from starlette.websockets import WebSocketDisconnect
    with client.websocket_connect("/ws") as watcher:
        with client.websocket_connect("/ws") as driver:
            token = drive(driver)
            watch(watcher, token)
        e, _ = until(watcher, "error")
        assert e.code == rpb.ERROR_CODE_NOT_FOUND and "ended" in e.message
        with pytest.raises(WebSocketDisconnect):
            watcher.receive_bytes()
    with client.websocket_connect("/ws") as late:
        send(late, watch=spb.Watch(token=token))
        assert until(late, "error")[0].code == rpb.ERROR_CODE_NOT_FOUND


def test_a_watcher_that_falls_behind_keeps_only_the_newest_frames():
    w = Watcher(session=None, share=None)
    for i in range(10):
        w.push(bytes([i]))
    assert list(w.frames) == [bytes([8]), bytes([9])] and len(w.frames) == WATCHER_QUEUE
    assert w.dropped == 8


# -- over real sockets and a real cluster -------------------------------------------------------

def moving_frames(live: Live, n: int) -> int:
    """Frames the driver gets while it sends `n` moving cameras, one every 20 ms."""
    got = 0
    for i in range(n):
        eye = (30 - 60 * i / n, 20, 40)
        live.send(camera=spb.CameraUpdate(camera=camera(eye, (5, 5, 5), (0, 0, 1)), moving=True,
                                          sequence=i + 1))
        deadline = time.time() + 0.02
        while (left := deadline - time.time()) > 0:
            try:
                m = live.recv(timeout=left)
            except TimeoutError:
                break
            got += m.WhichOneof("body") == "frame"
    return got


def stuck_watcher(ws_url: str, token: str) -> socket.socket:
    """A watcher that sends Watch and then reads nothing, on a socket with a small receive
    buffer: what the gateway sends it soon has nowhere to go."""
    host, port = ws_url.removeprefix("ws://").removesuffix("/ws").split(":")
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, int(port)))
    s.sendall(f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
              "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
              "Sec-WebSocket-Version: 13\r\n\r\n".encode())
    assert s.recv(4096).startswith(b"HTTP/1.1 101 ")
    payload = spb.ClientMessage(watch=spb.Watch(token=token)).SerializeToString()
    assert len(payload) < 126
    s.sendall(bytes([0x82, 0x80 | len(payload)]) + bytes(4) + payload)  # binary, mask of zeros
    return s


def test_a_watcher_that_stops_reading_does_not_slow_the_driver(tmp_path):
    # The kernel takes ~3 MB for a socket that is not read: the watched run is long enough to
    # fill that and then some (asserted: the watcher dropped frames).
    gateway_served = pytest.importorskip("gateway_served")
    with gateway_served.served(tmp_path) as gw:
        driver = Live(gw.ws_url)
        driver.hello(width=1600, height=1200, camera=CAMERA)
        driver.until("frame", accept=lambda f: f.refined)
        alone = moving_frames(driver, 150)
        driver.send(share=spb.ShareControl(share=True))
        token = driver.until("share").token
        stuck = stuck_watcher(gw.ws_url, token)
        driver.until("share", accept=lambda s: s.watchers == 1)
        watched = moving_frames(driver, 450)
        share = next(iter(gw.service.shares.values()))
        dropped = sum(w.dropped for w in share.watchers)
        stuck.close()
        driver.close()
        assert watched / 450 >= 0.8 * alone / 150, f"{watched} frames in 450 steps with a stuck watcher, {alone} in 150 without"
        assert dropped > 0, "the watcher never fell behind: the test shows nothing"
        assert not gw.log.problems()
