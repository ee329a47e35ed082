"""A gateway process (python -m gateway) over a real render cluster, and a WebSocket client for
its sessions: shared by the gateway tests and the gateway benchmark."""
from __future__ import annotations

import contextlib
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
            [*self.prefix, sys.executable, "-m", "gateway", "--host", self.host, "--port", str(self.port)],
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
