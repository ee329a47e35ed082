"""A fuzz target for the coordinator's FrameResults as the gateway reads them (issue 16): the real
coordinator's replies to the gateway are recorded, then a stand-in in its place answers each
request with one of them readdressed to it and mutated by fuzz.py (bytes that do not parse,
results for other requests, images that are not the JPEG or PNG asked for, other sizes, error
codes the cluster never sends, NaN figures). Snapshots and a live session ask for frames
meanwhile: each must get an image of its format and size or a coded error, in time, and once
the stand-in answers right again, a fresh session and a snapshot are served.
test_fuzz_gateway.py says what the targets share."""
from __future__ import annotations

import math
import random
import time

import httpx

import fuzz
from gateway_harness import Live, camera, rpb, spb
from gateway_served import served
from test_fuzz_gateway import CENTRE, MAGIC, error_problem, frame_problem, fresh_session_works

VIEWPORT = (160, 120)  # of the live sessions
SNAPSHOT = "/api/v1/datasets/ct/snapshot?width=64&height=48&format="


def capture_frame_results(gw) -> list[bytes]:
    """The real coordinator's replies to the gateway (snapshots as JPEG and PNG, a live session's
    moving and refined frames, a frame too costly to render) and to requests of the test's own
    that it refuses (an unknown dataset, a transfer function it does not know)."""
    with httpx.Client(base_url=gw.url, timeout=30) as http:
        for query in ("width=64&height=48&format=jpeg", "width=64&height=48&format=png", "mode=mip",
                      "width=96&height=72&shading=true&quality=50&format=jpeg"):
            assert http.get(f"/api/v1/datasets/ct/snapshot?{query}").status_code == 200, query
        r = http.get("/api/v1/datasets/ct/snapshot?width=4096&height=4096&step=0.01&mode=mip")
        assert r.json()["error"]["code"] == "too_large", r.text
    live = Live(gw.ws_url)
    try:
        live.hello("ct", *VIEWPORT)
        for sequence in range(1, 4):
            view = camera((40, 30 + sequence, 20), CENTRE, (0, 0, 1))
            live.send(camera=spb.CameraUpdate(camera=view, moving=sequence < 3, sequence=sequence))
            live.until("frame", accept=lambda f: (f.camera_sequence == sequence and
                                                  (f.refined or sequence < 3)))
    finally:
        live.close()
    asked = rpb.FrameRequest.FromString(gw.relay.requests[-1])
    for n, change in enumerate((lambda r: setattr(r, "dataset", "nope"),
                                lambda r: (r.transfer_function.ClearField("body"),
                                           setattr(r.transfer_function, "id", "never-sent")))):
        request = rpb.FrameRequest()
        request.CopyFrom(asked)
        request.request_id = 2**62 + n
        change(request)
        assert gw.relay.ask(request).HasField("error")
    return list(gw.relay.replies)


class StandIn:
    """The coordinator's place, for the relay: each request of a session or a snapshot is a case,
    answered by a captured reply readdressed to it and mutated; then, but for every TIMEOUT_EVERY
    cases, by the unmutated reply, which the gateway drops if it took the mutant. The readiness
    probe's requests are answered right, outside the cases."""
    TIMEOUT_EVERY = 40

    def __init__(self, corpus: list[bytes], mutator: fuzz.Mutator | None):
        results = [rpb.FrameResult.FromString(d) for d in corpus]
        self.errors = [r for r in results if r.HasField("error")]
        self.images = {f: [r for r in results if r.format == f and r not in self.errors] for f in MAGIC}
        assert all(self.images.values()) and self.errors, "the capture lacks a JPEG, a PNG or an error"
        self.mutator, self.case, self.sent = mutator, 0, {}

    def reply(self, request: rpb.FrameRequest, i: int) -> rpb.FrameResult:
        """Case i's captured reply (an error one time in five), readdressed to `request`."""
        pick = random.Random((self.mutator.seed if self.mutator else 0) * 1_000_003 + i)
        r = rpb.FrameResult()
        if self.mutator is not None and pick.random() < 0.2:
            r.CopyFrom(pick.choice(self.errors))
        else:
            r.CopyFrom(pick.choice(self.images[request.format]))
            r.width, r.height = request.settings.width, request.settings.height
        r.request_id = request.request_id
        return r

    def __call__(self, request: rpb.FrameRequest) -> list[bytes]:
        if self.mutator is None or not request.session:
            return [self.reply(request, 0).SerializeToString()]
        i, self.case = self.case, self.case + 1
        good = self.reply(request, i).SerializeToString()
        self.sent[i] = mutant = self.mutator.mutate(good, i)
        return [mutant] if i % self.TIMEOUT_EVERY == self.TIMEOUT_EVERY - 1 else [mutant, good]

    def describe(self, cases: range, note: str) -> str:
        last = cases[-1] if cases else self.case - 1
        return self.mutator.describe(last, f"cases {cases.start}-{cases.stop - 1}: {note}"
                                     if len(cases) > 1 else note, data=self.sent.get(last, b""))


def snapshot_problem(r: httpx.Response, fmt: str) -> str | None:
    if r.status_code == 200:
        ok = r.headers["content-type"] == f"image/{fmt}" and r.content.startswith(
            MAGIC[rpb.IMAGE_FORMAT_PNG if fmt == "png" else rpb.IMAGE_FORMAT_JPEG])
        return None if ok else f"200 with {r.headers['content-type']} {r.content[:8].hex()}"
    try:
        e = r.json()["error"]
        code = getattr(rpb, "ERROR_CODE_" + e["code"].upper())
    except (ValueError, KeyError, AttributeError, TypeError):
        return f"{r.status_code} without a coded error: {r.text[:200]!r}"
    return error_problem(rpb.Error(code=code, message=e["message"]), internal_passed_on=True)


def answer_problem(live: Live, sequence: int, still: bool, timeout_s=3.0) -> tuple[str | None, bool]:
    """What is wrong with the answer to a session's camera `sequence` (0: its Hello): a frame
    for it (the refined one for a still camera) or an Error, which must come within `timeout_s`
    (the gateway's frame timeout is shorter). Returns (problem or None, whether an Error came)."""
    deadline = time.time() + timeout_s
    while True:
        try:
            m = live.recv(timeout=max(0.01, deadline - time.time()))
        except TimeoutError:
            return f"no frame nor error within {timeout_s:g} s: the request hangs", True
        if m.WhichOneof("body") == "error":
            return error_problem(m.error, internal_passed_on=True), True
        if m.WhichOneof("body") == "frame":
            f = m.frame
            problem = frame_problem(f)
            if not problem and (f.width > VIEWPORT[0] or f.height > VIEWPORT[1]):
                problem = f"a frame of {f.width}x{f.height} for a {VIEWPORT[0]}x{VIEWPORT[1]} viewport"
            if problem or (f.camera_sequence == sequence and (f.refined or not still)):
                return problem or None, False


def test_mutated_frame_results_never_break_the_gateway(tmp_path):
    with served(tmp_path, frame_timeout_s=0.5) as gw:
        corpus = capture_frame_results(gw)
        stand_in = StandIn(corpus, fuzz.Mutator(corpus, fuzz.seed(), max_size=1 << 20))
        gw.relay.answer = stand_in
        failures, n = [], fuzz.iterations(300)

        def check(first: int, logged: int, problem: str | None) -> None:
            problem = "; ".join(filter(None, [problem, *gw.log.problems(logged)]))
            if problem:
                failures.append(stand_in.describe(range(first, stand_in.case), problem))

        with httpx.Client(base_url=gw.url, timeout=30) as http:  # snapshots: a request each
            while stand_in.case < n // 2:
                first, logged = stand_in.case, len(gw.log.records)
                fmt = ("png", "jpeg")[first % 2]
                check(first, logged, snapshot_problem(http.get(SNAPSHOT + fmt), fmt))
        # A session flying, a request for each camera (more for refining a still one). After an
        # Error the session would wait to retry: a new one asks at once.
        live, sequence = None, 0
        try:
            while stand_in.case < n:
                first, logged, sequence = stand_in.case, len(gw.log.records), sequence + 1
                still = sequence % 5 == 0
                if live is None:
                    live, sequence, still = Live(gw.ws_url), 0, True
                    live.send(hello=spb.Hello(dataset="ct", width=VIEWPORT[0], height=VIEWPORT[1]))
                else:
                    live.send(camera=spb.CameraUpdate(
                        camera=camera((40, 20 + sequence % 20, 20), CENTRE, (0, 0, 1)),
                        moving=not still, sequence=sequence))
                problem, refused = answer_problem(live, sequence, still)
                check(first, logged, problem)
                if refused:
                    live.close()
                    live = None
        finally:
            if live is not None:
                live.close()
        gw.relay.answer = StandIn(corpus, None)  # a coordinator that answers right again
        fresh_session_works(gw.ws_url)
        assert httpx.get(gw.url + SNAPSHOT + "png").status_code == 200
        assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:20])


# What the target found, each passed on to clients (or a 500) before cluster.malformed.
BAD_REPLIES = {
    "an error code the cluster never sends": lambda r: r.error.CopyFrom(rpb.Error(code=65, message="x")),
    "ERROR_CODE_UNSPECIFIED": lambda r: r.error.CopyFrom(rpb.Error(message="x")),
    "a JPEG for a PNG": lambda r: setattr(r, "format", rpb.IMAGE_FORMAT_JPEG),
    "bytes that are no PNG": lambda r: setattr(r, "image", b"\x00" * 64),
    "an unknown format": lambda r: setattr(r, "format", 9),
    "another size": lambda r: setattr(r, "width", 0),
    "a NaN render time": lambda r: setattr(r.stats, "ms", math.nan),
    "negative bytes moved": lambda r: setattr(r.stats, "tile_bytes", -1),
}


def test_replies_the_fuzzing_found_get_a_clear_error(tmp_path):
    with served(tmp_path) as gw:
        right = StandIn(capture_frame_results(gw), None)
        for what, change in BAD_REPLIES.items():
            def answer(request, change=change):
                r = right.reply(request, 0)
                change(r)
                return [r.SerializeToString()]
            gw.relay.answer = answer
            r = httpx.get(gw.url + SNAPSHOT + "png", timeout=30)
            assert (r.status_code, r.json()["error"]["code"]) == (503, "unavailable"), (what, r.text)
            assert "malformed reply" in r.json()["error"]["message"], what
        gw.relay.answer = lambda request: [right.reply(request, 0).SerializeToString()]
        assert httpx.get(gw.url + SNAPSHOT + "png").status_code == 200
        assert not gw.log.problems()
