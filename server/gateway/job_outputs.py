"""The files of the offline render jobs, and the disk they take.

A job has one folder under the jobs directory: frames/00000.png... while it renders, then
frames.zip and video.mp4. Each of those two is written under a .part name and renamed, so a file
with its final name is whole; the frames go only once the job is marked done. So a gateway that
dies at any point finds, on starting again, either the frames to go on from or a finished job.

The bytes in the directory are counted as they are written and removed, and recounted between
jobs, for the limits: a job's frames, ZIP and MP4 together (a ZIP as large as the frames is
reserved while they are rendered), and the directory as a whole.
"""
from __future__ import annotations

import os
import shutil
import stat
import subprocess
import threading
import zipfile
from pathlib import Path

from .errors import ApiError
from .protocol import render


FFMPEG_TIMEOUT_S = 3600


class Stopped(Exception):
    """The packaging stopped because its job was cancelled."""


def ffmpeg() -> str:
    import imageio_ffmpeg
    return imageio_ffmpeg.get_ffmpeg_exe()


def du(path: Path) -> int:
    """The bytes of the files under `path` (0 if there is nothing)."""
    try:
        st = path.lstat()
    except (FileNotFoundError, NotADirectoryError):
        return 0
    if not stat.S_ISDIR(st.st_mode):
        return st.st_size
    total = 0
    for folder, _, files in os.walk(path):
        for name in files:
            try:
                total += os.lstat(os.path.join(folder, name)).st_size
            except FileNotFoundError:  # removed while we walk
                pass
    return total


def gib(n: int) -> str:
    return f"{n / (1 << 30):.3g} GiB" if n >= 1 << 30 else f"{n:,} bytes"


class JobOutputs:
    def __init__(self, root: Path, job_max_bytes: int, quota_bytes: int):
        self.root = root
        self.job_max_bytes = job_max_bytes
        self.quota_bytes = quota_bytes
        self.used = 0  # bytes in `root`; changed on the event loop only
        root.mkdir(parents=True, exist_ok=True)

    def folder(self, jid: str) -> Path:
        return self.root / jid

    def frames(self, jid: str) -> Path:
        return self.root / jid / "frames"

    def finished(self, jid: str) -> bool:
        """Whether the job's ZIP and MP4 are whole, that is: only marking it done is left."""
        return all((self.folder(jid) / name).is_file() for name in ("frames.zip", "video.mp4"))

    def full(self) -> bool:
        return self.used >= self.quota_bytes

    def check(self, job_bytes: int, dir_bytes: int) -> None:
        """Refuses a write after which the job would take `job_bytes` and the directory
        `dir_bytes`."""
        if job_bytes > self.job_max_bytes:
            raise ApiError(render.ERROR_CODE_TOO_LARGE,
                           f"the job's frames, ZIP and MP4 would pass the limit of "
                           f"{gib(self.job_max_bytes)} a job (RENDASUNDER_JOB_MAX_BYTES)")
        if dir_bytes > self.quota_bytes:
            raise ApiError(render.ERROR_CODE_TOO_LARGE,
                           f"the render jobs would pass their disk quota of "
                           f"{gib(self.quota_bytes)} (RENDASUNDER_JOBS_QUOTA): delete finished "
                           "jobs to make room")

    def write_frame(self, jid: str, index: int, data: bytes, frames_bytes: int) -> int:
        """Writes frame `index` of a job whose frames take `frames_bytes`; returns what they
        take after it."""
        path = self.frames(jid) / f"{index:05d}.png"
        before = path.stat().st_size if path.exists() else 0  # a job that resumes rewrites one
        after = frames_bytes - before + len(data)
        self.check(2 * after, self.used - before + len(data) + after)  # the ZIP to come
        path.write_bytes(data)
        self.used += len(data) - before
        return after

    # -- in a thread -----------------------------------------------------------------------------

    def package(self, jid: str, fps: float, stop: threading.Event) -> int:
        """Makes frames.zip and video.mp4 from the frames, each unless it is there already;
        returns the bytes they added. Ends soon after `stop` is set, raising Stopped."""
        root, frames = self.folder(jid), self.frames(jid)
        frames_bytes, added = du(frames), 0
        if not (root / "frames.zip").exists():
            part = root / "frames.zip.part"
            with zipfile.ZipFile(part, "w", zipfile.ZIP_STORED) as z:
                for png in sorted(frames.glob("*.png")):
                    if stop.is_set():
                        raise Stopped()
                    z.write(png, png.name)
            added += part.stat().st_size
            part.rename(root / "frames.zip")
        if not (root / "video.mp4").exists():
            part = root / "video.mp4.part"
            self._encode(frames, fps, part, stop)
            size = part.stat().st_size
            try:
                self.check(frames_bytes + du(root / "frames.zip") + size, self.used + added + size)
            except ApiError:
                part.unlink()
                raise
            added += size
            part.rename(root / "video.mp4")
        return added

    @staticmethod
    def _encode(frames: Path, fps: float, out: Path, stop: threading.Event) -> None:
        cmd = [ffmpeg(), "-y", "-v", "error", "-framerate", str(fps), "-i", str(frames / "%05d.png"),
               "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4",
               str(out)]
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        waited = 0.0
        while True:
            try:
                _, err = p.communicate(timeout=0.2)
                break
            except subprocess.TimeoutExpired:
                waited += 0.2
                if stop.is_set() or waited > FFMPEG_TIMEOUT_S:
                    p.kill()
                    p.communicate()
                    if stop.is_set():
                        raise Stopped()
                    raise RuntimeError(f"ffmpeg took more than {FFMPEG_TIMEOUT_S} s")
        if p.returncode != 0:
            raise RuntimeError("ffmpeg: " + err.strip()[-500:])

    @staticmethod
    def remove_path(path: Path) -> int:
        """Removes a job's folder, its frames, or whatever has their name; returns the bytes it
        took."""
        freed = du(path)
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        elif path.exists() or path.is_symlink():
            path.unlink()
        return freed

    def leftovers(self, statuses: dict[str, str]) -> list[Path]:
        """What the jobs directory holds that no job needs, given every job's status: the
        folders of jobs deleted, failed or cancelled, and the frames of done jobs, that a gateway
        which died meanwhile left."""
        out = []
        for p in self.root.iterdir():
            status = statuses.get(p.name)
            if status in (None, "failed", "cancelled"):
                out.append(p)
            elif status == "done" and (p / "frames").exists():
                out.append(p / "frames")
        return out
