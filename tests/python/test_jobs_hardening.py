"""Offline render jobs under hostile or unlucky use (issue 16, item 6 and the low items on jobs):
a job is priced before it is accepted; its bytes, the jobs directory's and the jobs at once are
bounded; DELETE and the retention remove outputs; one job's failure does not stop the runner; a
ZIP survives a gateway that dies before marking its job done; an overloaded cluster is ridden
out. The gateway runs in this process over a cluster that answers with real PNGs, so the jobs
write real frames, ZIPs and MP4s."""
from __future__ import annotations

import asyncio
import contextlib
import sqlite3
import struct
import threading
import time
import zipfile
import zlib

import numpy as np
from fastapi.testclient import TestClient

from gateway_inprocess import FakeCluster, config
from gateway.app import create_app
from gateway.config import Config
from gateway.domain import Frame
from gateway.errors import ApiError
from gateway.protocol import render

W, H = 32, 24


def noise_png(width: int, height: int, seed: bytes) -> bytes:
    """An RGB PNG of noise from `seed`: it does not compress, so it takes ~3 bytes a pixel."""
    rng = np.random.default_rng(int.from_bytes(seed[:8], "little"))
    rows = rng.integers(0, 256, (height, width * 3), dtype=np.uint8)
    raw = b"".join(b"\0" + row.tobytes() for row in rows)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


class PngCluster(FakeCluster):
    """FakeCluster, its frames as real PNGs. While `hold` is clear no frame comes back; the first
    `overloaded` frames of jobs are answered OVERLOADED, as a coordinator with full queues does.
    Once `hold_after` job frames are answered, `hold` is cleared: a job stays running."""

    def __init__(self, overloaded: int = 0):
        super().__init__()
        self.hold = threading.Event()
        self.hold.set()
        self.overloaded = overloaded
        self.job_requests = 0
        self.hold_after: int | None = None

    async def render(self, dataset, camera, settings, tf, **kw) -> Frame:
        await asyncio.sleep(0)  # a frame comes back from another process, later
        while not self.hold.is_set():
            await asyncio.sleep(0.01)
        f = await super().render(dataset, camera, settings, tf, **kw)
        if kw.get("session", "").startswith("job-"):
            self.job_requests += 1
            if self.job_requests == self.hold_after:
                self.hold.clear()
            if self.overloaded > 0:
                self.overloaded -= 1
                raise ApiError(render.ERROR_CODE_OVERLOADED, "too many frames pending")
        return Frame(noise_png(settings.width, settings.height, f.image[8:]), render.IMAGE_FORMAT_PNG,
                     settings.width, settings.height, f.stats, f.render_ms)


@contextlib.contextmanager
def jobs_gateway(work, cluster: PngCluster | None = None, **overrides):
    cluster = cluster or PngCluster()
    with TestClient(create_app(config(work, **overrides), cluster)) as client:
        yield client, cluster


def flight_path(client, seconds: float) -> str:
    keyframes = [{"t": t, "camera": {"eye": [5 + 30 * t, 4.5, 35], "center": [5.5, 4.5, 5], "up": [0, 1, 0]}}
                 for t in (0, seconds)]
    r = client.post("/api/v1/flightpaths", json={"name": "p", "keyframes": keyframes})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def start(client, pid: str, fps=4, width=W, height=H):
    return client.post("/api/v1/jobs", json={"path": pid, "dataset": "ct", "width": width,
                                             "height": height, "fps": fps})


def wait(client, jid: str, until=("done", "failed", "cancelled"), timeout=30) -> dict:
    deadline = time.time() + timeout
    while (job := client.get(f"/api/v1/jobs/{jid}").json()).get("status") not in until:
        assert time.time() < deadline, job
        time.sleep(0.05)
    return job


def gone(path, timeout=5) -> bool:
    """Whether `path` is removed within `timeout` (a failed job's outputs go just after it is
    marked failed)."""
    deadline = time.time() + timeout
    while path.exists() and time.time() < deadline:
        time.sleep(0.02)
    return not path.exists()


# -- quotas ---------------------------------------------------------------------------------------

def test_a_job_is_priced_before_it_is_accepted(tmp_path, monkeypatch):
    # Before: 100,000 frames at 4096x4096 were accepted (~1.7e12 pixels, terabytes of PNG).
    with jobs_gateway(tmp_path) as (client, cluster):
        cluster.hold.clear()  # what is accepted is not rendered here
        long = flight_path(client, 100_000 / 30 - 0.01)
        r = start(client, long, fps=30, width=4096, height=4096)
        assert r.status_code == 413, r.text
        message = r.json()["error"]["message"]
        assert "100000 frames of 4096x4096" in message and "RENDASUNDER_JOB_MAX_PIXELS" in message
        r = start(client, flight_path(client, 200_000 / 120), fps=120, width=8, height=8)
        assert r.status_code == 413 and "RENDASUNDER_JOB_MAX_FRAMES" in r.json()["error"]["message"]
        assert start(client, long, fps=30, width=64, height=48).status_code == 201  # 3e8 pixels
        assert client.get("/api/v1/jobs").json()["jobs"][0]["total"] == 100_000
    for name, value in [("JOB_MAX_FRAMES", "50"), ("JOB_MAX_PIXELS", "1000000"), ("JOB_MAX_BYTES", "2048"),
                        ("JOBS_QUOTA", "4096"), ("MAX_JOBS", "7"), ("MAX_QUEUED_JOBS", "3"),
                        ("JOB_RETENTION_S", "3600")]:
        monkeypatch.setenv("RENDASUNDER_" + name, value)
    c = Config.from_env()
    assert (c.job_max_frames, c.job_max_pixels, c.job_max_bytes, c.jobs_quota_bytes, c.max_jobs,
            c.max_queued_jobs, c.job_retention_s) == (50, 1_000_000, 2048, 4096, 7, 3, 3600)
    with jobs_gateway(tmp_path / "small", job_max_pixels=1_000_000) as (client, cluster):
        cluster.hold.clear()
        r = start(client, flight_path(client, 10), fps=30, width=W, height=H)  # 301 x 768 pixels
        assert r.status_code == 201, r.text
        r = start(client, flight_path(client, 10), fps=30, width=64, height=64)
        assert r.status_code == 413 and "1,000,000" in r.json()["error"]["message"]


def test_jobs_queued_and_stored_at_once_are_capped(tmp_path):
    with jobs_gateway(tmp_path, max_queued_jobs=2, max_jobs=3) as (client, cluster):
        cluster.hold.clear()
        pid = flight_path(client, 1)
        a, b = start(client, pid).json()["id"], start(client, pid).json()["id"]
        r = start(client, pid)
        assert r.status_code == 429 and "2 render jobs are queued or running" in r.json()["error"]["message"]
        assert client.post(f"/api/v1/jobs/{a}/cancel").json()["status"] == "cancelled"
        assert start(client, pid).status_code == 201  # 2 queued, 1 cancelled: 3 stored
        client.post(f"/api/v1/jobs/{b}/cancel")
        r = start(client, pid)
        assert r.status_code == 409 and "3 render jobs are stored" in r.json()["error"]["message"]
        assert client.delete(f"/api/v1/jobs/{a}").status_code == 204
        assert start(client, pid).status_code == 201
        assert len(client.get("/api/v1/jobs").json()["jobs"]) == 3


def test_a_job_over_its_byte_limit_fails_and_the_next_completes(tmp_path):
    # Before: a job's output had no bound at all. 32x24 noise frames take ~2.4 kB, so 9 frames
    # and their ZIP pass 30 kB at the 7th frame; 3 frames, their ZIP and MP4 do not.
    with jobs_gateway(tmp_path, job_max_bytes=30_000) as (client, _):
        big = start(client, flight_path(client, 2)).json()
        small = start(client, flight_path(client, 0.5)).json()
        job = wait(client, big["id"])
        assert job["status"] == "failed" and 3 <= job["done"] < 9, job
        assert "RENDASUNDER_JOB_MAX_BYTES" in job["error"] and "30,000 bytes" in job["error"]
        assert gone(tmp_path / "jobs" / big["id"])  # its frames
        assert wait(client, small["id"])["status"] == "done"
        outputs = tmp_path / "jobs" / small["id"]
        assert sorted(p.name for p in outputs.iterdir()) == ["frames.zip", "video.mp4"]
        assert sum(p.stat().st_size for p in outputs.iterdir()) <= 30_000


def test_the_jobs_directory_has_a_disk_quota(tmp_path):
    # Before: jobs could fill the disk. A 3-frame job takes ~15 kB once done (~22 kB at its peak).
    with jobs_gateway(tmp_path, jobs_quota_bytes=40_000) as (client, _):
        first = start(client, flight_path(client, 0.5)).json()
        assert wait(client, first["id"])["status"] == "done"
        used = sum(p.stat().st_size for p in (tmp_path / "jobs").rglob("*") if p.is_file())
        assert 10_000 < used < 25_000
        second = start(client, flight_path(client, 2)).json()
        job = wait(client, second["id"])
        assert job["status"] == "failed" and "disk quota of 40,000 bytes" in job["error"], job
        assert gone(tmp_path / "jobs" / second["id"])
    with jobs_gateway(tmp_path, jobs_quota_bytes=used) as (client, _):  # the operator lowers it
        r = start(client, flight_path(client, 0.5))
        assert r.status_code == 409 and "RENDASUNDER_JOBS_QUOTA" in r.json()["error"]["message"], r.text
        assert client.delete(f"/api/v1/jobs/{first['id']}").status_code == 204
        assert start(client, flight_path(client, 0.5)).status_code == 201


# -- deletion and retention -----------------------------------------------------------------------

def test_delete_removes_a_job_and_its_outputs(tmp_path):
    # Before: DELETE only cancelled; the frames, ZIP and MP4 stayed on the disk for ever.
    with jobs_gateway(tmp_path) as (client, cluster):
        pid = flight_path(client, 0.5)
        done = start(client, pid).json()
        assert wait(client, done["id"])["status"] == "done"
        assert (tmp_path / "jobs" / done["id"] / "video.mp4").is_file()
        assert client.delete(f"/api/v1/jobs/{done['id']}").status_code == 204
        assert not (tmp_path / "jobs" / done["id"]).exists()
        assert client.get(f"/api/v1/jobs/{done['id']}").status_code == 404
        assert client.get(f"/api/v1/jobs/{done['id']}/frames.zip").status_code == 404
        assert client.delete(f"/api/v1/jobs/{done['id']}").status_code == 404
        # A running job: cancelled mid-frame, then removed; the runner goes on to the next. Its
        # second frame is held, so it is still running however fast the first one went.
        cluster.hold_after = cluster.job_requests + 1
        running = start(client, flight_path(client, 2)).json()
        wait(client, running["id"], until=("running",))
        while not list((tmp_path / "jobs" / running["id"] / "frames").glob("*.png")):
            time.sleep(0.02)
        after = start(client, pid).json()
        t0 = time.time()
        assert client.delete(f"/api/v1/jobs/{running['id']}").status_code == 204
        assert time.time() - t0 < 2
        assert not (tmp_path / "jobs" / running["id"]).exists()
        cluster.hold.set()
        assert wait(client, after["id"])["status"] == "done"
        assert [j["id"] for j in client.get("/api/v1/jobs").json()["jobs"]] == [after["id"]]


def test_finished_jobs_are_removed_after_the_retention(tmp_path):
    # Before: finished jobs and their outputs were kept for ever.
    with jobs_gateway(tmp_path, job_retention_s=1.0) as (client, _):
        pid = flight_path(client, 0.5)
        done = start(client, pid).json()
        assert wait(client, done["id"])["status"] == "done"
        cancelled = start(client, pid).json()
        client.post(f"/api/v1/jobs/{cancelled['id']}/cancel")
        deadline = time.time() + 10
        while client.get("/api/v1/jobs").json()["jobs"]:
            assert time.time() < deadline, client.get("/api/v1/jobs").json()
            time.sleep(0.1)
        assert client.get(f"/api/v1/jobs/{done['id']}").status_code == 404
        assert list((tmp_path / "jobs").iterdir()) == []


def test_what_no_job_needs_is_removed_from_the_jobs_directory(tmp_path):
    # Before: what a gateway that died mid-removal left stayed on the disk for ever.
    with jobs_gateway(tmp_path) as (client, _):
        pid = flight_path(client, 0.5)
        done, failed = start(client, pid).json()["id"], start(client, pid).json()["id"]
        assert wait(client, done)["status"] == "done"
        client.post(f"/api/v1/jobs/{failed}/cancel")
    jobs = tmp_path / "jobs"
    with sqlite3.connect(tmp_path / "gateway.sqlite3") as db:
        db.execute("UPDATE jobs SET status = 'failed', error = 'x' WHERE id = ?", (failed,))
    for leftover in (jobs / "0123abcd" / "frames", jobs / done / "frames", jobs / failed / "frames"):
        leftover.mkdir(parents=True)
        (leftover / "00000.png").write_bytes(b"\0" * 1000)
    with jobs_gateway(tmp_path) as (client, _):
        assert gone(jobs / "0123abcd") and gone(jobs / done / "frames") and gone(jobs / failed)
        assert sorted(p.name for p in (jobs / done).iterdir()) == ["frames.zip", "video.mp4"]
        assert client.get(f"/api/v1/jobs/{done}/frames.zip").status_code == 200


# -- the runner ------------------------------------------------------------------------------------

def test_a_job_whose_output_cannot_be_written_fails_and_the_next_completes(tmp_path):
    # Before: the job's folder was made outside the runner's try, so the error ended the runner
    # and every job after it stayed queued for ever.
    with jobs_gateway(tmp_path) as (client, cluster):
        cluster.hold.clear()
        pid = flight_path(client, 0.5)
        first, blocked, last = (start(client, pid).json()["id"] for _ in range(3))
        (tmp_path / "jobs" / blocked).write_text("not a folder")  # where its frames would go
        cluster.hold.set()
        assert wait(client, first)["status"] == "done"
        job = wait(client, blocked)
        assert job["status"] == "failed" and job["error"].startswith("its output could not be written")
        assert str(tmp_path) not in job["error"]
        assert wait(client, last)["status"] == "done"
        # A frame that cannot be written mid-job fails that job too, and the runner goes on.
        cluster.hold.clear()
        mid, after = start(client, pid).json()["id"], start(client, pid).json()["id"]
        (tmp_path / "jobs" / mid / "frames" / "00001.png").mkdir(parents=True)
        cluster.hold.set()
        job = wait(client, mid)
        assert job["status"] == "failed" and job["done"] == 1 and "could not be written" in job["error"]
        assert wait(client, after)["status"] == "done"


def test_a_zip_survives_a_gateway_that_died_before_marking_its_job_done(tmp_path):
    # Before: the frames went before the job was marked done, so a gateway that died between
    # the two found a running job with no frames, zipped nothing over its ZIP, and failed it.
    with jobs_gateway(tmp_path) as (client, _):
        jid = start(client, flight_path(client, 0.5)).json()["id"]
        assert wait(client, jid)["status"] == "done"
    folder = tmp_path / "jobs" / jid
    zipped = (folder / "frames.zip").read_bytes()
    with zipfile.ZipFile(folder / "frames.zip") as z:
        assert z.namelist() == ["00000.png", "00001.png", "00002.png"]
    with sqlite3.connect(tmp_path / "gateway.sqlite3") as db:  # as it was just before "done"
        db.execute("UPDATE jobs SET status = 'running', finished = NULL WHERE id = ?", (jid,))
    with jobs_gateway(tmp_path) as (client, cluster):
        job = wait(client, jid)
        assert job["status"] == "done" and job["done"] == 3, job
        assert client.get(job["zip"]).content == zipped
        assert cluster.job_requests == 0  # nothing rendered again
    # And just before the frames went, with them still there: done, and then they go.
    frames = folder / "frames"
    frames.mkdir()
    with zipfile.ZipFile(folder / "frames.zip") as z:
        z.extractall(frames)
    with sqlite3.connect(tmp_path / "gateway.sqlite3") as db:
        db.execute("UPDATE jobs SET status = 'running', finished = NULL WHERE id = ?", (jid,))
    with jobs_gateway(tmp_path) as (client, cluster):
        assert wait(client, jid)["status"] == "done"
        assert (folder / "frames.zip").read_bytes() == zipped and cluster.job_requests == 0
        assert gone(frames)


def test_a_job_rides_out_an_overloaded_cluster(tmp_path, monkeypatch):
    # Before: the first OVERLOADED answer failed the job.
    with jobs_gateway(tmp_path, PngCluster(overloaded=3)) as (client, cluster):
        job = wait(client, start(client, flight_path(client, 0.5)).json()["id"])
        assert job["status"] == "done" and job["done"] == 3, job
        assert cluster.job_requests == 3 + 3
    # Bounded: a cluster that stays overloaded fails the job, after the last of the delays.
    import gateway.jobs
    monkeypatch.setattr(gateway.jobs, "RETRY_DELAYS_S", (0.01, 0.02))
    with jobs_gateway(tmp_path / "stays", PngCluster(overloaded=1000)) as (client, cluster):
        job = wait(client, start(client, flight_path(client, 0.5)).json()["id"])
        assert job["status"] == "failed" and "stayed overloaded for frame 0, tried 3 times" in job["error"]
        assert cluster.job_requests == 3


def test_cancelled_jobs_leave_no_state_in_the_runner(tmp_path):
    # Before: Jobs._cancelled kept the id of every job ever cancelled.
    with jobs_gateway(tmp_path, max_queued_jobs=4) as (client, cluster):
        jobs = client.app.state.jobs
        pid = flight_path(client, 2)
        cluster.hold.clear()
        for _ in range(30):
            jid = start(client, pid).json()["id"]
            assert client.delete(f"/api/v1/jobs/{jid}").status_code in (200, 204)
        cluster.hold.set()
        kept = {k: len(v) for k, v in vars(jobs).items() if isinstance(v, (set, dict, list, tuple))}
        assert all(n <= 2 for n in kept.values()), kept
