"""Gateway configuration, from the environment (every name starts with RENDASUNDER_)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _env(name: str, default: str) -> str:
    return os.environ.get("RENDASUNDER_" + name, default)


@dataclass
class Config:
    coordinator: str = "tcp://127.0.0.1:7000"      # RENDASUNDER_COORDINATOR
    data_dir: Path = ROOT / "data"                  # RENDASUNDER_DATA: dataset folders
    default_dataset: str = "invesalius_cranium_ct"  # RENDASUNDER_DEFAULT_DATASET: /readyz waits for it
    build_dir: Path = ROOT / "build"                # RENDASUNDER_BUILD: bin/ and python/
    database: Path = ROOT / "var" / "gateway.sqlite3"  # RENDASUNDER_DB: flight paths, jobs
    jobs_dir: Path = ROOT / "var" / "jobs"          # RENDASUNDER_JOBS: offline render outputs
    client_dir: Path = ROOT / "client-web" / "dist" # RENDASUNDER_CLIENT: the built browser client
    flightpath_dir: Path = ROOT / "flightpaths"     # built-in suites
    token: str = ""                                 # RENDASUNDER_TOKEN: bearer token, empty = none
    curve_key: str = ""                             # RENDASUNDER_CURVE_KEY: the cluster's key file
    cors_origins: list[str] = field(default_factory=list)  # RENDASUNDER_CORS_ORIGINS, comma separated
    # RENDASUNDER_ALLOWED_HOSTS, comma separated: the Host names it answers; empty: any
    # (__main__ limits a loopback-bound gateway to loopback names).
    allowed_hosts: list[str] = field(default_factory=list)
    max_width: int = 4096                           # RENDASUNDER_MAX_SIZE=WxH
    max_height: int = 4096
    frame_timeout_s: float = 10.0                   # a frame not back by then: cluster unavailable
    target_fps: float = 25.0                        # RENDASUNDER_TARGET_FPS: held while moving
    still_after_s: float = 0.25                     # no camera update for this long: refine
    job_share: float = 0.25                         # RENDASUNDER_JOB_SHARE: of the cluster, with live sessions
    max_message_bytes: int = 64 * 1024              # WebSocket messages from clients
    flood_messages_per_s: int = 400                 # beyond: coalesced; 3 s of it: closed
    # RENDASUNDER_MAX_BODY_BYTES: REST request bodies. The largest a client needs is a flight
    # path of 10,000 keyframes (~170 bytes each: ~1.7 MB) or a snapshot with a transfer function
    # of 4096 points a curve (~0.6 MB); ingestions carry only paths.
    max_body_bytes: int = 4 << 20
    max_sessions: int = 64                          # RENDASUNDER_MAX_SESSIONS: live, at once
    # RENDASUNDER_IN_FLIGHT: frames a session may have out, 1 or 2. The coordinator renders one
    # frame at a time, so a second only hides the network round trip, and costs a frame time of
    # latency (bench/gateway.py measures both): 1 unless the link to the cluster is slow.
    in_flight_per_session: int = 1
    # Offline render jobs (jobs.py). Frames and pixels are priced when a job is asked for; bytes
    # are counted as it writes, a ZIP of its frames reserved before it is made.
    job_max_frames: int = 100_000                   # RENDASUNDER_JOB_MAX_FRAMES
    # RENDASUNDER_JOB_MAX_PIXELS: frames x width x height, ~4,800 frames at 1920x1080.
    job_max_pixels: int = 10_000_000_000
    job_max_bytes: int = 16 << 30                   # RENDASUNDER_JOB_MAX_BYTES: frames, ZIP, MP4
    jobs_quota_bytes: int = 64 << 30                # RENDASUNDER_JOBS_QUOTA: the jobs directory
    max_jobs: int = 200                             # RENDASUNDER_MAX_JOBS: stored, finished or not
    max_queued_jobs: int = 16                       # RENDASUNDER_MAX_QUEUED_JOBS: queued or running
    job_retention_s: float = 7 * 86400.0            # RENDASUNDER_JOB_RETENTION_S: finished jobs kept

    @property
    def render_binary(self) -> Path:
        """rendasunder-render, which says the core's presets, limits and defaults."""
        return self.build_dir / "bin" / "rendasunder-render"

    @classmethod
    def from_env(cls) -> "Config":
        c = cls()
        c.coordinator = _env("COORDINATOR", c.coordinator)
        c.data_dir = Path(_env("DATA", str(c.data_dir))).resolve()
        c.default_dataset = _env("DEFAULT_DATASET", c.default_dataset)
        c.build_dir = Path(_env("BUILD", str(c.build_dir))).resolve()
        c.database = Path(_env("DB", str(c.database)))
        c.jobs_dir = Path(_env("JOBS", str(c.jobs_dir)))
        c.client_dir = Path(_env("CLIENT", str(c.client_dir)))
        c.token = _env("TOKEN", "")
        c.curve_key = _env("CURVE_KEY", "")
        c.cors_origins = [o.strip() for o in _env("CORS_ORIGINS", "").split(",") if o.strip()]
        c.allowed_hosts = [h.strip() for h in _env("ALLOWED_HOSTS", "").split(",") if h.strip()]
        w, _, h = _env("MAX_SIZE", f"{c.max_width}x{c.max_height}").partition("x")
        c.max_width, c.max_height = int(w), int(h)
        c.target_fps = float(_env("TARGET_FPS", str(c.target_fps)))
        c.job_share = float(_env("JOB_SHARE", str(c.job_share)))
        c.max_body_bytes = int(_env("MAX_BODY_BYTES", str(c.max_body_bytes)))
        c.max_sessions = int(_env("MAX_SESSIONS", str(c.max_sessions)))
        c.in_flight_per_session = int(_env("IN_FLIGHT", str(c.in_flight_per_session)))
        c.job_max_frames = int(_env("JOB_MAX_FRAMES", str(c.job_max_frames)))
        c.job_max_pixels = int(_env("JOB_MAX_PIXELS", str(c.job_max_pixels)))
        c.job_max_bytes = int(_env("JOB_MAX_BYTES", str(c.job_max_bytes)))
        c.jobs_quota_bytes = int(_env("JOBS_QUOTA", str(c.jobs_quota_bytes)))
        c.max_jobs = int(_env("MAX_JOBS", str(c.max_jobs)))
        c.max_queued_jobs = int(_env("MAX_QUEUED_JOBS", str(c.max_queued_jobs)))
        c.job_retention_s = float(_env("JOB_RETENTION_S", str(c.job_retention_s)))
        if min(c.job_max_frames, c.job_max_pixels, c.job_max_bytes, c.jobs_quota_bytes,
               c.max_jobs, c.max_queued_jobs, c.job_retention_s) <= 0:
            raise ValueError("the RENDASUNDER_JOB* and RENDASUNDER_MAX_*JOBS limits must be positive")
        if c.in_flight_per_session not in (1, 2):
            raise ValueError("RENDASUNDER_IN_FLIGHT must be 1 or 2")
        return c
