"""Offline renders of a flight path at full quality: PNG frames, then a ZIP of them and an MP4
(H.264, by the ffmpeg that the imageio-ffmpeg wheel ships).

Jobs are rows in the store, so they outlive the page that started them and the gateway itself:
one interrupted by a restart resumes from its first missing frame. One job renders at a time, one
frame at a time; while live sessions are active it pauses after each frame so that it takes at
most `job_share` of the cluster's time away from them.
"""
from __future__ import annotations

import asyncio
import logging
import math
import shutil
import subprocess
import time
import zipfile
from pathlib import Path

from . import cameras
from .errors import ApiError, invalid
from .models import JobBody, JobSettings
from .protocol import render
from .service import Service

log = logging.getLogger("rendasunder.gateway")

MAX_FRAMES = 100_000


def render_settings(s: Service, width: int, height: int, st: JobSettings) -> render.RenderSettings:
    return s.settings(width, height, step=st.step, shading=st.shading, mode=st.mode, clip=st.clip)


def ffmpeg() -> str:
    import imageio_ffmpeg
    return imageio_ffmpeg.get_ffmpeg_exe()


class Jobs:
    def __init__(self, service: Service):
        self.service = service
        self.dir = service.config.jobs_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        self._wake = asyncio.Event()
        self._cancelled: set[str] = set()
        self._task: asyncio.Task | None = None

    async def start(self) -> None:
        for job in self.service.store.unfinished_jobs():
            log.info("render job %s resumes at frame %d of %d", job["id"], job["done"], job["total"])
        self._task = asyncio.create_task(self._run())
        self._wake.set()

    async def stop(self) -> None:
        if self._task:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass

    def create(self, body: JobBody) -> dict:
        s = self.service
        ds = s.datasets.get(body.dataset if body.dataset is not None else s.default_dataset().id)
        duration = cameras.FlightPath(s.flightpaths.resolve(body.path, ds)).duration
        width, height = s.size(body.width, body.height)
        fps = body.fps
        if not math.isfinite(fps) or not 1 <= fps <= 120:
            raise invalid("fps must be between 1 and 120")
        if width % 2 or height % 2:
            raise invalid("width and height must be even (H.264 with 4:2:0 chroma)")
        tf = ds.default_preset if body.tf is None else body.tf
        s.transfer_function(tf, ds)  # validates
        render_settings(s, width, height, body.settings)  # validates
        total = int(math.floor(duration * fps + 1e-9)) + 1
        if total > MAX_FRAMES:
            raise invalid(f"{total} frames is more than the limit of {MAX_FRAMES}")
        spec = {"path": body.path, "dataset": ds.id, "width": width, "height": height, "fps": fps,
                "tf": tf, "settings": body.settings.model_dump(mode="json", exclude_unset=True),
                "duration": duration}
        job = s.store.create_job(spec, total)
        self._wake.set()
        return self.describe(job)

    def cancel(self, jid: str) -> dict:
        job = self.service.store.get_job(jid)
        if job["status"] in ("queued", "running"):
            self._cancelled.add(jid)
            self.service.store.update_job(jid, status="cancelled")
        return self.describe(self.service.store.get_job(jid))

    def describe(self, job: dict) -> dict:
        out = dict(job)
        out["progress"] = job["done"] / job["total"] if job["total"] else 0
        if job["status"] == "done":
            out["zip"] = f"/api/v1/jobs/{job['id']}/frames.zip"
            out["mp4"] = f"/api/v1/jobs/{job['id']}/video.mp4"
        return out

    def output(self, jid: str, name: str) -> Path:
        job = self.service.store.get_job(jid)
        if job["status"] != "done":
            raise ApiError(render.ERROR_CODE_CONFLICT, f"render job '{jid}' is {job['status']}, not done")
        return self.dir / jid / name

    # -- the renderer --------------------------------------------------------------------------

    async def _run(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            for job in self.service.store.unfinished_jobs():
                if job["id"] not in self._cancelled:
                    await self._render(job)

    async def _render(self, job: dict) -> None:
        s, jid = self.service, job["id"]
        folder = self.dir / jid / "frames"
        folder.mkdir(parents=True, exist_ok=True)
        s.store.update_job(jid, status="running")
        try:
            ds = s.datasets.get(job["dataset"])
            path = cameras.FlightPath(s.flightpaths.resolve(job["path"], ds))
            tf = s.transfer_function(job["tf"], ds)
            settings = render_settings(s, job["width"], job["height"],
                                       JobSettings.model_validate(job["settings"]))
            done = job["done"]
            while done < job["total"]:
                if jid in self._cancelled:
                    return
                out = folder / f"{done:05d}.png"
                t0 = time.perf_counter()
                try:
                    frame = await s.render(ds, path.at(done / job["fps"]), settings, tf, png=True,
                                           session=f"job-{jid}", kind="job", timeout_s=60)
                except ApiError as e:
                    if e.code == render.ERROR_CODE_UNAVAILABLE:  # wait for the cluster, keep the frames
                        await asyncio.sleep(1)
                        continue
                    raise
                out.write_bytes(frame.image)
                done += 1
                s.store.update_job(jid, done=done)
                took = time.perf_counter() - t0
                if time.time() - s.last_live_frame < 1.0:  # live sessions are being served
                    share = s.config.job_share
                    await asyncio.sleep(took * (1 - share) / share)
            await asyncio.to_thread(self._package, folder, job)
            s.store.update_job(jid, status="done")
            log.info("render job %s done: %d frames", jid, job["total"])
        except ApiError as e:
            s.store.update_job(jid, status="failed", error=e.message)
        except Exception as e:  # a bug or a full disk: the job fails, the gateway keeps serving
            log.exception("render job %s failed", jid)
            s.store.update_job(jid, status="failed", error=f"{type(e).__name__}: {e}")

    @staticmethod
    def _package(folder: Path, job: dict) -> None:
        root = folder.parent
        with zipfile.ZipFile(root / "frames.zip.part", "w", zipfile.ZIP_STORED) as z:
            for png in sorted(folder.glob("*.png")):
                z.write(png, png.name)
        (root / "frames.zip.part").rename(root / "frames.zip")
        cmd = [ffmpeg(), "-y", "-v", "error", "-framerate", str(job["fps"]), "-i",
               str(folder / "%05d.png"), "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-movflags", "+faststart", "-f", "mp4", str(root / "video.mp4.part")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
        if r.returncode != 0:
            raise RuntimeError("ffmpeg: " + r.stderr.strip()[-500:])
        (root / "video.mp4.part").rename(root / "video.mp4")
        shutil.rmtree(folder, ignore_errors=True)  # the ZIP has them
