"""A gateway process (python -m gateway) over a real render cluster, and a WebSocket client for
its sessions: shared by the gateway tests and the gateway benchmark."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("RENDASUNDER_BUILD", ROOT / "build")).resolve()  # the gateway runs in server/
sys.path.insert(0, str(BUILD / "python"))
from rendasunder.v1 import render_pb2 as rpb  # noqa: E402
from rendasunder.v1 import session_pb2 as spb  # noqa: E402


CT_CENTRE = (122.02, 122.02, 80.25)  # of the bundled CT head, in world units

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gateway:
    def __init__(self, workdir: Path, coordinator: str, data: Path, dataset="ct", env=None,
                 wait_ready=True, host="127.0.0.1", prefix=()):
        """`prefix` runs it inside something, e.g. ("ip", "netns", "exec", NS), at `host`."""
        self.workdir, self.port, self.host, self.prefix = workdir, free_port(), host, list(prefix)
        self.url = f"http://{host}:{self.port}"
        self.ws_url = f"ws://{host}:{self.port}/ws"
        self.env = {**os.environ, "RENDASUNDER_COORDINATOR": coordinator,
                    "RENDASUNDER_DATA": str(data), "RENDASUNDER_DEFAULT_DATASET": dataset,
                    "RENDASUNDER_DB": str(workdir / "gateway.sqlite3"),
                    "RENDASUNDER_JOBS": str(workdir / "jobs"), "RENDASUNDER_BUILD": str(BUILD),
                    "RENDASUNDER_CLIENT": str(workdir / "no-client"), **(env or {})}
        self.start(wait_ready)

    def start(self, wait_ready=True) -> None:
        self.log = open(self.workdir / f"gateway_{self.port}.log", "a")
        self.proc = subprocess.Popen(
            [*self.prefix, sys.executable, "-m", "gateway", "--host", self.host, "--port", str(self.port),
             # the test networks (namespaces) are trusted: no token there
             *([] if self.host == "127.0.0.1" else ["--insecure"])],
            cwd=ROOT / "server",
            env=self.env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                r = httpx.get(self.url + ("/readyz" if wait_ready else "/healthz"), timeout=2)
                if r.status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError("gateway did not come up:\n" + self.logs())

    def logs(self) -> str:
        return Path(self.log.name).read_text()

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()

    def get(self, path, **kw):
        return httpx.get(self.url + path, timeout=60, **kw)

    def post(self, path, json=None, **kw):
        return httpx.post(self.url + path, json=json, timeout=60, **kw)


@contextlib.contextmanager
def cluster_and_gateway(work: Path, workers: int):
    """A real cluster over the CT head and a gateway in front of it, stopped after."""
    from test_cluster import Cluster
    cluster = Cluster(work, workers=workers)
    gateway = Gateway(work, cluster.url, cluster.data)
    try:
        yield cluster, gateway
    finally:
        gateway.stop()
        cluster.stop()


class Live:
    """A WebSocket session, driven synchronously."""

    def __init__(self, url: str, **kw):
        self._connection = connect(url, max_size=64 << 20, **kw)
        self.ws = self._connection.__enter__()

    def close(self):
        self._connection.__exit__(None, None, None)

    def send(self, **body) -> None:
        self.ws.send(spb.ClientMessage(**body).SerializeToString())

    def recv(self, timeout=30) -> spb.ServerMessage:
        m = spb.ServerMessage()
        m.ParseFromString(self.ws.recv(timeout=timeout))
        return m

    def until(self, kind: str, timeout=30, accept=lambda m: True):
        """The next message of a kind (skipping the others) that `accept` takes."""
        deadline = time.time() + timeout
        while True:
            left = deadline - time.time()
            if left <= 0:
                raise TimeoutError(f"no {kind} within {timeout} s")
            m = self.recv(timeout=left)
            if m.WhichOneof("body") == kind and accept(getattr(m, kind)):
                return getattr(m, kind)

    def hello(self, dataset="ct", width=320, height=240, camera=None):
        h = spb.Hello(dataset=dataset, width=width, height=height)
        if camera is not None:
            h.camera.CopyFrom(camera)
        self.send(hello=h)
        return self.until("session_info")


def camera(eye, center, up, fov=30.0) -> rpb.Camera:
    c = rpb.Camera(fov_deg=fov)
    for name, v in (("eye", eye), ("center", center), ("up", up)):
        p = getattr(c, name)
        p.x, p.y, p.z = v
    return c


# Bad REST input and the coded error each gets: (method, url, body, status, code). The datasets
# are the bundled CT head's "ct", or one of that name (gateway_inprocess.py).
CAM = {"eye": [300, 420, 200], "center": list(CT_CENTRE), "up": [0, 0, 1]}
def body_kwargs(body) -> dict:
    """A BAD_REST body as request keywords: raw text as it is, anything else as JSON (NaN kept)."""
    if isinstance(body, str):
        return {"content": body, "headers": {"content-type": "application/json"}}
    if body is not None:
        return {"content": json.dumps(body, allow_nan=True), "headers": {"content-type": "application/json"}}
    return {}


BAD_REST = [
    ("get", "/api/v1/datasets/nope", None, 404, "unknown_dataset"),
    ("get", "/api/v1/datasets/nope/snapshot", None, 404, "unknown_dataset"),
    ("get", "/api/v1/datasets/..%2F..%2Fetc/snapshot", None, 404, "not_found"),
    ("get", "/api/v1/datasets/.hidden/snapshot", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?width=100000", None, 413, "too_large"),
    ("get", "/api/v1/datasets/ct/snapshot?width=0", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?width=abc", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?azimuth=nan", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?distance=inf", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?quality=101", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?format=gif", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?tf=plaid", None, 404, "not_found"),
    ("get", "/api/v1/datasets/ct/snapshot?mode=xray", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?filter=nearest", None, 400, "invalid_request"),
    ("get", "/api/v1/datasets/ct/snapshot?step=0", None, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": {**CAM, "eye": [1, "x", 2]}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": {**CAM, "eye": list(CT_CENTRE)}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": {**CAM, "up": [0, 0, 0]}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": {**CAM, "fov": 190}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": CAM, "width": 5000, "height": 5000}, 413, "too_large"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": CAM, "tf": {"opacity": [[0, 2]], "color": [[0, 1, 1, 1]]}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": CAM, "tf": {"opacity": [[9, 0], [1, 0]], "color": [[0, 1, 1, 1]]}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"camera": CAM, "tf": {"opacity": "x"}}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", {"nothing": 1}, 400, "invalid_request"),
    ("post", "/api/v1/datasets/ct/snapshot", "not json", 400, "invalid_request"),
    ("get", "/api/v1/presets/plaid", None, 404, "not_found"),
    ("get", "/api/v1/flightpaths/nope", None, 404, "not_found"),
    ("get", "/api/v1/flightpaths/..%2F..", None, 404, "not_found"),
    ("patch", "/api/v1/flightpaths/axisorbit", {"name": "mine"}, 409, "conflict"),
    ("delete", "/api/v1/flightpaths/typicalview", None, 409, "conflict"),
    ("post", "/api/v1/flightpaths", {"name": "x", "keyframes": []}, 400, "invalid_request"),
    ("post", "/api/v1/flightpaths", {"name": "", "keyframes": [{"t": 0, "camera": CAM}]}, 400, "invalid_request"),
    ("post", "/api/v1/flightpaths", {"name": "x", "keyframes": [{"t": 1, "camera": CAM}, {"t": 0, "camera": CAM}]}, 400, "invalid_request"),
    ("post", "/api/v1/flightpaths", {"name": "x", "keyframes": [{"t": 0, "camera": {**CAM, "eye": [float("nan")] * 3}}]}, 400, "invalid_request"),
    ("post", "/api/v1/jobs", {"path": "nope"}, 404, "not_found"),
    ("post", "/api/v1/jobs", {"path": "axisorbit", "width": 801}, 400, "invalid_request"),
    ("get", "/api/v1/jobs/nope", None, 404, "not_found"),
    ("get", "/api/v1/no-such-route", None, 404, "not_found"),
]
