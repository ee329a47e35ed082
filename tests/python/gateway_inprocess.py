"""The gateway in this process, for fast tests: the FastAPI app under Starlette's TestClient with a
fake cluster in place of the coordinator connection, over small datasets written to a temporary
folder. (test_gateway.py runs the same gateway as a process over a real cluster.)"""
from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import sys
import threading
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from gateway_harness import BUILD, ROOT

sys.path.insert(0, str(ROOT / "server"))
from gateway.app import create_app  # noqa: E402
from gateway.config import Config  # noqa: E402
from gateway.domain import Frame, TransferFunction  # noqa: E402
from gateway.errors import ApiError  # noqa: E402
from gateway.protocol import render  # noqa: E402

# Two datasets: by the first-view rule, "ct" is a CT (bone, z up) and "blob" is not.
DATASETS = {"ct": ((12, 10, 6), (1.0, 1.0, 2.0)), "blob": ((8, 8, 8), (0.5, 0.5, 0.5))}


class FakeCluster:
    """The Cluster's interface, in process: a frame's image is a digest of everything it was asked
    with, so equal requests give equal images and different ones differ."""

    def __init__(self):
        self.connected = False
        self.requests: list[dict] = []
        self.max_accumulate = 64  # beyond it a request is TOO_LARGE, as the cluster's sample limit
        self.accumulations = threading.Event()  # cleared: accumulated frames wait until it is set
        self.accumulations.set()

    async def start(self) -> None:
        self.connected = True

    async def stop(self) -> None:
        self.connected = False

    async def render(self, dataset: str, camera: render.Camera, settings: render.RenderSettings,
                     tf: TransferFunction, *, png: bool = False, quality: int = 0,
                     session: str = "", timeout_s: float | None = None, accumulate: int = 1,
                     yields: bool = False) -> Frame:
        self.requests.append({"dataset": dataset, "camera": camera, "settings": settings, "tf": tf,
                              "png": png, "quality": quality, "session": session,
                              "accumulate": accumulate, "yields": yields})
        while accumulate > 1 and not self.accumulations.is_set():
            await asyncio.sleep(0.005)
        if accumulate > self.max_accumulate:
            raise ApiError(render.ERROR_CODE_TOO_LARGE, f"{accumulate} frames would pass the sample limit")
        digest = hashlib.sha256(b"".join([dataset.encode(), camera.SerializeToString(),
                                          settings.SerializeToString(), tf.id.encode(),
                                          str((tf.version, png, quality)).encode()])).digest()
        image = (b"\x89PNG\r\n\x1a\n" if png else b"\xff\xd8\xff") + digest
        fmt = render.IMAGE_FORMAT_PNG if png else render.IMAGE_FORMAT_JPEG
        return Frame(image, fmt, settings.width, settings.height, render.FrameStats(ms=2.0), 2.5)


def write_datasets(data: Path) -> None:
    for name, (dims, spacing) in DATASETS.items():
        folder = data / name
        folder.mkdir(parents=True)
        voxels = np.arange(np.prod(dims), dtype=np.uint64) % 256
        (folder / "volume.raw").write_bytes(voxels.astype(np.uint8).tobytes())
        (folder / "meta.json").write_text(json.dumps(
            {"raw_file": "volume.raw", "dims": list(dims), "dtype": "uint8", "spacing": list(spacing)}))


def config(work: Path, **overrides) -> Config:
    data = work / "data"
    if not data.exists():
        write_datasets(data)
    c = Config(data_dir=data, default_dataset="ct", build_dir=BUILD,
               database=work / "gateway.sqlite3", jobs_dir=work / "jobs",
               client_dir=work / "no-client", flightpath_dir=ROOT / "flightpaths")
    for k, v in overrides.items():
        setattr(c, k, v)
    return c


@contextlib.contextmanager
def gateway(work: Path, **overrides):
    """(TestClient, FakeCluster) for a gateway over the test datasets in `work`."""
    cluster = FakeCluster()
    with TestClient(create_app(config(work, **overrides), cluster)) as client:
        yield client, cluster


def raw_request(client: TestClient, method: str, path: str, chunks, headers=()) -> tuple[int, bytes, int]:
    """One request straight to the app under `client` as an ASGI server gives it, the body in the
    pieces `chunks` yields, read only as the app asks for them (TestClient reads a whole body
    first). Returns the status, the response body and how many pieces the app read."""
    pieces, read, sent = iter(chunks), 0, []

    async def receive():
        nonlocal read
        piece = next(pieces, None)
        if piece is None:
            return {"type": "http.request", "body": b"", "more_body": False}
        read += 1
        return {"type": "http.request", "body": piece, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method,
             "scheme": "http", "path": path, "raw_path": path.encode(), "query_string": b"",
             "root_path": "", "client": ("127.0.0.1", 50000), "server": ("testserver", 80),
             "headers": [(b"host", b"testserver"), *((k.encode(), v.encode()) for k, v in headers)],
             "state": {}}
    client.portal.call(client.app, scope, receive, send)
    status = next(m["status"] for m in sent if m["type"] == "http.response.start")
    return status, b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body"), read
