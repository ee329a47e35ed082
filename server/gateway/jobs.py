"""Offline renders of a flight path at full quality: PNG frames, then a ZIP of them and an MP4
(H.264, by the ffmpeg that the imageio-ffmpeg wheel ships).

Jobs are rows in the store, so they outlive the page that started them and the gateway itself:
one interrupted by a restart resumes from its first missing frame (job_outputs.py says why that
is safe at any point). One job renders at a time, one frame at a time; while live sessions are
active it pauses after each frame so that it takes at most `job_share` of the cluster's time
away from them.

Every cost is bounded: a job's frames and pixels when it is asked for, its bytes and the jobs
directory's as it writes, the jobs queued and stored at once; finished jobs are removed after
`job_retention_s`. The runner renders each job in a task of its own, so cancelling a job is
cancelling its task, and whatever goes wrong in one job fails that job, not the runner.
"""
from __future__ import annotations

import asyncio
import errno
import logging
import math
import threading
import time
from pathlib import Path

from . import cameras
from .errors import ApiError, invalid, not_found
from .job_outputs import JobOutputs, du, gib
from .models import JobBody, JobSettings
from .protocol import render
from .service import Service
from .store import conflict

log = logging.getLogger("rendasunder.gateway")

# Before each new try of a frame the cluster answered OVERLOADED: about 70 s in all, then the job
# fails. UNAVAILABLE (the cluster is down) is waited out without a bound, keeping the frames.
RETRY_DELAYS_S = tuple(min(5.0, 0.05 * 2 ** k) for k in range(20))
SWEEP_S = 60.0  # at least this often, between jobs: retention and the disk recount


def render_settings(s: Service, width: int, height: int, st: JobSettings) -> render.RenderSettings:
    return s.settings(width, height, step=st.step, shading=st.shading, mode=st.mode, clip=st.clip,
                      clip_box=st.clip_box, filter=st.filter)


def too_large(message: str) -> ApiError:
    return ApiError(render.ERROR_CODE_TOO_LARGE, message)


def failure(e: BaseException) -> str:
    """What a job that failed with `e` says, without the server's paths."""
    if isinstance(e, ApiError):
        return e.message
    if isinstance(e, OSError) and e.errno == errno.ENOSPC:
        return "the disk that holds the render jobs is full"
    if isinstance(e, OSError):
        return f"its output could not be written: {e.strerror or type(e).__name__}"
    return f"{type(e).__name__}: {e}"


class Jobs:
    def __init__(self, service: Service):
        self.service = service
        c = service.config
        self.outputs = JobOutputs(c.jobs_dir, c.job_max_bytes, c.jobs_quota_bytes)
        self._wake = asyncio.Event()
        self._task: asyncio.Task | None = None            # the runner
        self._running: tuple[str, asyncio.Task] | None = None  # the job it renders, and its task

    async def start(self) -> None:
        self.outputs.used = await asyncio.to_thread(du, self.outputs.root)
        for job in self.service.store.unfinished_jobs():
            log.info("render job %s resumes at frame %d of %d", job["id"], job["done"], job["total"])
        self._task = asyncio.create_task(self._run())
        self._wake.set()

    async def stop(self) -> None:
        if self._task:
            self._task.cancel()
            await asyncio.wait([self._task])

    def create(self, body: JobBody) -> dict:
        s, c = self.service, self.service.config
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
        if not math.isfinite(duration * fps):
            raise invalid("the flight path's duration must be finite")
        total = int(math.floor(duration * fps + 1e-9)) + 1
        if total > c.job_max_frames:
            raise too_large(f"{total} frames is more than the limit of {c.job_max_frames} a job "
                            "(RENDASUNDER_JOB_MAX_FRAMES)")
        if total * width * height > c.job_max_pixels:
            raise too_large(f"{total} frames of {width}x{height} are {total * width * height:,} "
                            f"pixels, more than the {c.job_max_pixels:,} a job may render "
                            "(RENDASUNDER_JOB_MAX_PIXELS)")
        if self.outputs.full():
            raise conflict(f"the render jobs take {gib(self.outputs.used)}, their whole disk quota "
                           f"(RENDASUNDER_JOBS_QUOTA): delete finished jobs to start another")
        settings = body.settings.model_dump(mode="json", exclude_unset=True)
        if ds.default_shading:  # a label map is shaded unless asked otherwise (datasets.py)
            settings.setdefault("shading", True)
        spec = {"path": body.path, "dataset": ds.id, "width": width, "height": height, "fps": fps,
                "tf": tf, "settings": settings, "duration": duration}
        job = s.store.create_job(spec, total, c.max_jobs, c.max_queued_jobs)
        self._wake.set()
        return self.describe(job)

    async def cancel(self, jid: str) -> dict:
        """Stops a queued or running job; its row stays, saying so, until the retention ends."""
        if self.service.store.finish_job(jid, "cancelled"):
            await self._stop(jid)
            await self._remove(jid)
        return self.describe(self.service.store.get_job(jid))

    async def delete(self, jid: str) -> None:
        """Stops the job if it is queued or running, then removes its outputs and its row."""
        self.service.store.get_job(jid)  # not_found
        self.service.store.finish_job(jid, "cancelled")  # so the runner does not pick it again
        await self._stop(jid)
        await self._remove(jid)
        self.service.store.delete_job(jid)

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
        path = self.outputs.folder(jid) / name
        if not path.is_file():
            raise not_found(f"render job '{jid}' has no {name} (removed from the disk)")
        return path

    async def _stop(self, jid: str) -> None:
        if self._running and self._running[0] == jid:
            task = self._running[1]
            task.cancel()
            await asyncio.wait([task])

    async def _remove(self, jid: str) -> None:
        await self._remove_path(self.outputs.folder(jid))

    async def _remove_path(self, path: Path) -> None:
        freed = await asyncio.to_thread(self.outputs.remove_path, path)
        self.outputs.used = max(0, self.outputs.used - freed)

    # -- the runner ----------------------------------------------------------------------------

    async def _run(self) -> None:
        while True:
            try:
                await self._sweep()
            except Exception:
                log.exception("render jobs: the sweep failed")
            try:
                job = self.service.store.next_job()
            except Exception:
                log.exception("render jobs: could not read the queue")
                job = None
            if job is None:
                every = max(0.5, min(SWEEP_S, self.service.config.job_retention_s))
                # Not asyncio.wait_for: in Python 3.11 it can swallow a cancellation that comes as
                # its timeout expires, and stop() then waited for ever (seen once in the tests).
                try:
                    async with asyncio.timeout(every):
                        await self._wake.wait()
                except TimeoutError:
                    pass
                self._wake.clear()
                continue
            await self._run_one(job)

    async def _run_one(self, job: dict) -> None:
        jid = job["id"]
        task = asyncio.create_task(self._render(job))
        self._running = (jid, task)
        try:
            await asyncio.wait([task])
        except asyncio.CancelledError:  # the gateway stops: the job resumes when it starts again
            task.cancel()
            await asyncio.wait([task])
            raise
        finally:
            self._running = None
        if task.cancelled() or task.exception() is None:
            return
        e = task.exception()
        message = failure(e)
        if isinstance(e, ApiError):
            log.warning("render job %s failed: %s", jid, message)
        else:  # a bug or the disk: the job fails, the runner goes on to the next
            log.error("render job %s failed", jid, exc_info=e)
        try:
            if self.service.store.finish_job(jid, "failed", message):
                await self._remove(jid)
        except Exception:
            log.exception("render job %s: could not mark it failed", jid)
            await asyncio.sleep(1)

    async def _sweep(self) -> None:
        """Between jobs: removes the jobs finished more than the retention ago, and what the
        jobs directory holds that no job needs; recounts the directory's bytes."""
        store, retention = self.service.store, self.service.config.job_retention_s
        for jid in store.jobs_finished_before(time.time() - retention):
            await self._remove(jid)
            store.delete_job(jid)
            log.info("render job %s removed, %g s after it finished", jid, retention)
        for path in await asyncio.to_thread(self.outputs.leftovers, store.job_statuses()):
            log.info("render jobs: removing %s, which no job needs", path.relative_to(self.outputs.root))
            await self._remove_path(path)
        self.outputs.used = await asyncio.to_thread(du, self.outputs.root)

    async def _render(self, job: dict) -> None:
        s, jid, out = self.service, job["id"], self.outputs
        if out.finished(jid):  # it died after packaging, before or after marking the job done
            await self._done(job)
            return
        s.store.update_job(jid, status="running")
        out.frames(jid).mkdir(parents=True, exist_ok=True)
        frames_bytes = await asyncio.to_thread(du, out.frames(jid))
        ds = s.datasets.get(job["dataset"])
        path = cameras.FlightPath(s.flightpaths.resolve(job["path"], ds))
        tf = s.transfer_function(job["tf"], ds)
        settings = render_settings(s, job["width"], job["height"],
                                   JobSettings.model_validate(job["settings"]))
        done = job["done"]
        while done < job["total"]:
            t0 = time.perf_counter()
            frame = await self._frame(jid, done, lambda: s.render(
                ds, path.at(done / job["fps"]), settings, tf, png=True, session=f"job-{jid}",
                kind="job", timeout_s=60))
            frames_bytes = out.write_frame(jid, done, frame.image, frames_bytes)
            done += 1
            s.store.update_job(jid, done=done)
            took = time.perf_counter() - t0
            if time.time() - s.last_live_frame < 1.0:  # live sessions are being served
                share = s.config.job_share
                await asyncio.sleep(took * (1 - share) / share)
        await self._package(job)
        await self._done(job)

    @staticmethod
    async def _frame(jid: str, n: int, render_it):
        """Frame `n`, by `render_it`, tried again while the cluster is down or (a bounded number
        of times, further apart each time) overloaded."""
        delays = iter(RETRY_DELAYS_S)
        while True:
            try:
                return await render_it()
            except ApiError as e:
                if e.code == render.ERROR_CODE_UNAVAILABLE:  # wait for the cluster, keep the frames
                    await asyncio.sleep(1)
                    continue
                if e.code != render.ERROR_CODE_OVERLOADED:
                    raise
                delay = next(delays, None)
                if delay is None:
                    raise ApiError(e.code, f"the render cluster stayed overloaded for frame {n}, "
                                           f"tried {len(RETRY_DELAYS_S) + 1} times: {e.message}")
                log.info("render job %s: the cluster is overloaded, frame %d again in %g s",
                         jid, n, delay)
                await asyncio.sleep(delay)

    async def _package(self, job: dict) -> None:
        """The ZIP and the MP4, in a thread; a cancelled job stops it and waits for it to end,
        so its folder is not removed under it."""
        stop = threading.Event()
        work = asyncio.ensure_future(asyncio.to_thread(self.outputs.package, job["id"], job["fps"], stop))
        try:
            self.outputs.used += await asyncio.shield(work)
        except asyncio.CancelledError:
            stop.set()
            await asyncio.wait([work])
            if not work.cancelled() and work.exception() is None:
                self.outputs.used += work.result()
            raise

    async def _done(self, job: dict) -> None:
        if self.service.store.finish_job(job["id"], "done"):
            log.info("render job %s done: %d frames", job["id"], job["total"])
        await self._remove_path(self.outputs.frames(job["id"]))  # the ZIP has them
