"""Fuzz targets for what the gateway decodes off its sockets (issue 16), each from real captured
messages mutated by fuzz.py. Here the ClientMessages of the WebSocket at /ws, recorded from a
real session that uses every kind, and what the targets share; the coordinator's FrameResults in
test_fuzz_gateway_results.py, the REST requests in test_fuzz_gateway_rest.py.

Each target runs fuzz.iterations(...) cases (a few seconds; RENDASUNDER_FUZZ_ITERATIONS for
more, as bench/fuzz.py does) from fuzz.seed(). A failure names its cases with the seed that
reproduces them. The gateway must never fail: every mutant gets a coded Error (never INTERNAL),
a frame that is an image, or a clean close; nothing it logs is an error or a traceback; and it
serves a fresh session after the mutants."""
from __future__ import annotations

import time

from websockets.exceptions import ConnectionClosed

import fuzz
from gateway_harness import Live, camera, rpb, spb
from gateway_served import served

MAGIC = {rpb.IMAGE_FORMAT_JPEG: b"\xff\xd8\xff", rpb.IMAGE_FORMAT_PNG: b"\x89PNG\r\n\x1a\n"}
GATEWAY_BUG = "internal error (logged)"  # the gateway's message for an exception it did not expect
CLEAN_CLOSES = (1000, 1003, 1007, 1008, 1009)  # normal, unacceptable data, bad data, policy, too big
MAX_MESSAGE = 64 * 1024  # Config.max_message_bytes
CENTRE = (6.0, 5.0, 6.0)  # of gateway_inprocess's "ct", 12 x 10 x 6 voxels of 1 x 1 x 2


def name(enum, value: int) -> str:
    return enum.Name(value) if value in enum.values() else str(value)


def frame_problem(f: spb.Frame) -> str | None:
    if not f.image.startswith(MAGIC.get(f.format, b"?")):
        return f"a frame that is not a {name(rpb.ImageFormat, f.format)} image ({f.image[:8].hex()})"
    if f.width < 1 or f.height < 1:
        return f"a frame of {f.width}x{f.height}"
    return None


def error_problem(e: rpb.Error, internal_passed_on: bool = False) -> str | None:
    """What is wrong with an Error from the gateway: no code of ErrorCode, no message, or
    INTERNAL (a bug). `internal_passed_on`: the coordinator's own INTERNAL, passed on, is fine,
    but not the gateway's, which says it logged a bug."""
    internal = e.code == rpb.ERROR_CODE_INTERNAL
    coded = (e.code in rpb.ErrorCode.values() and e.code != rpb.ERROR_CODE_UNSPECIFIED and
             (internal_passed_on or not internal))
    if not coded or not e.message or e.message == GATEWAY_BUG:
        return f"error {name(rpb.ErrorCode, e.code)}: {e.message[:200]!r}"
    return None


class Recording(Live):
    """A session whose messages are recorded as they go on the socket; each step waits for what
    it should do, and any Error fails the capture."""

    def __init__(self, url: str):
        super().__init__(url)
        self.sent: list[bytes] = []

    def send(self, **body) -> None:
        data = spb.ClientMessage(**body).SerializeToString()
        self.sent.append(data)
        self.ws.send(data)

    def expect(self, kind: str, accept=lambda m: True, timeout=30):
        deadline = time.time() + timeout
        while True:
            m = self.recv(timeout=max(0.01, deadline - time.time()))
            assert m.WhichOneof("body") != "error", m.error
            if m.WhichOneof("body") == kind and accept(getattr(m, kind)):
                return getattr(m, kind)


def capture_client_messages(url: str) -> list[bytes]:
    """Every ClientMessage kind as a real session sends it, each doing what it says."""
    live = Recording(url)
    F, S = spb.FlightPathControl, spb.SessionSettings
    try:
        live.hello("ct", 320, 240)
        live.expect("frame")
        view = camera((40, 30, 20), CENTRE, (0, 0, 1))
        live.hello("ct", 256, 192, camera=view)
        live.send(camera=spb.CameraUpdate(camera=camera((38, 34, 18), CENTRE, (0, 0, 1)),
                                          moving=True, sequence=1, client_time_ms=1234.5))
        live.expect("frame", lambda f: f.camera_sequence == 1)
        live.send(camera=spb.CameraUpdate(camera=view, moving=False, sequence=2, client_time_ms=1300.25))
        live.expect("frame", lambda f: f.camera_sequence == 2 and f.refined)
        live.send(joystick=spb.Joystick(yaw=0.4, pitch=-0.2, roll=0.1, strafe_x=0.3, strafe_y=-0.3,
                                        forward=0.5, speed=2.5))
        live.expect("frame", lambda f: not f.refined)
        live.send(joystick=spb.Joystick())
        live.send(viewport=spb.Viewport(width=200, height=150))
        live.send(transfer_function=spb.TransferFunctionChange(preset="bone"))
        tf = spb.TransferFunctionChange()
        tf.body.unit_distance = 2.0
        for value, alpha in ((0, 0), (60, 0.1), (255, 0.9)):
            tf.body.opacity.add(value=value, alpha=alpha)
        for value, r, g, b in ((0, 0, 0, 0), (128, 1, 0.5, 0.2), (255, 1, 1, 1)):
            tf.body.color.add(value=value, r=r, g=g, b=b)
        live.send(transfer_function=tf)
        settings = S(step=0.5, shading=True, mode=rpb.MODE_MIP, target_fps=30, quality=80, lossless=True)
        settings.clip.normal.z, settings.clip.offset = 1, 8.0
        live.send(settings=settings)
        live.expect("frame", lambda f: f.format == rpb.IMAGE_FORMAT_PNG and f.refined)
        live.send(settings=S(mode=rpb.MODE_COMPOSITE, lossless=False))
        live.send(flight_path=F(action=F.ACTION_PLAY, path="axisorbit", loop=True, speed=2))
        live.expect("playback", lambda p: p.playing)
        live.send(flight_path=F(action=F.ACTION_SEEK, time_s=1.5))
        live.expect("playback", lambda p: p.time_s >= 1.5)
        live.send(flight_path=F(action=F.ACTION_PAUSE))
        live.expect("playback", lambda p: not p.playing)
        live.send(flight_path=F(action=F.ACTION_PLAY, path="typicalview", frame_exact=True, fps=10))
        live.expect("frame", lambda f: f.playback.frame_exact)
        live.send(flight_path=F(action=F.ACTION_STOP))
        live.expect("playback", lambda p: not p.playing)
        live.send(ping=spb.Ping(client_time_ms=99.5))
        live.expect("pong", lambda p: p.client_time_ms == 99.5)
    finally:
        live.close()
    return live.sent


def exchange(live: Live, data: bytes, as_text: bool, barrier: float) -> tuple[str | None, bool]:
    """One mutant, then a Ping: (what went wrong, or None; whether the session ended). Messages
    are handled in order, so the Pong comes once the mutant has been."""
    try:
        live.ws.send(data.decode("latin-1") if as_text else data)
        live.send(ping=spb.Ping(client_time_ms=barrier))
        deadline = time.time() + 10
        while True:
            m = live.recv(timeout=max(0.01, deadline - time.time()))
            kind = m.WhichOneof("body")
            problem = (error_problem(m.error) if kind == "error" else
                       frame_problem(m.frame) if kind == "frame" else None)
            if problem:
                return problem, False
            if kind == "pong" and m.pong.client_time_ms == barrier:
                return None, False
    except TimeoutError:
        return "no Pong within 10 s: the session hangs", True
    except ConnectionClosed as e:
        code = e.rcvd.code if e.rcvd else None
        return (None if code in CLEAN_CLOSES else f"the session closed with {code}"), True


def fresh_session_works(url: str) -> None:
    live = Live(url)
    try:
        info = live.hello("ct", 160, 120)
        assert info.session and list(info.dataset.dims) == [12, 10, 6]
        assert frame_problem(live.until("frame", timeout=30)) is None
    finally:
        live.close()


def test_mutated_client_messages_get_a_coded_error_and_never_break_the_gateway(tmp_path):
    # The flood guard off: the mutants come faster than any client is allowed to send.
    with served(tmp_path, flood_messages_per_s=10**9) as gw:
        corpus = capture_client_messages(gw.ws_url)
        mutator = fuzz.Mutator(corpus, fuzz.seed(), max_size=2 * MAX_MESSAGE)
        failures, live = [], None
        for i, _, data in mutator.cases(fuzz.iterations(600)):
            if live is None or i % 50 == 0:  # a new session now and then, and after a close
                if live is not None:
                    live.close()
                live = Live(gw.ws_url)
                live.ws.send(corpus[0])  # the captured Hello
            logged = len(gw.log.records)
            problem, ended = exchange(live, data, as_text=i % 97 == 96, barrier=i + 0.5)
            problem = "; ".join(filter(None, [problem, *gw.log.problems(logged)]))
            if problem:
                failures.append(mutator.describe(i, problem))
            if ended:
                live = None
        if live is not None:
            live.close()
        fresh_session_works(gw.ws_url)
        assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:20])
        assert not gw.log.problems()
