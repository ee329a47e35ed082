"""Prometheus metrics at /metrics: frames served, frame latency, fps per session, per-worker
load and bytes moved between workers."""
from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

_LATENCY_BUCKETS = (0.005, 0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 1, 2, 5, 10)


class Metrics:
    def __init__(self):
        r = self.registry = CollectorRegistry()
        self.frames = Counter("rendasunder_frames", "Frames served", ["kind"], registry=r)
        self.latency = Histogram("rendasunder_frame_latency_seconds",
                                 "Request to frame at the gateway (cluster round trip included)",
                                 ["kind"], buckets=_LATENCY_BUCKETS, registry=r)
        self.overhead = Histogram("rendasunder_gateway_overhead_seconds",
                                  "The gateway's own time per live frame (cluster excluded)",
                                  buckets=(0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05), registry=r)
        self.sessions = Gauge("rendasunder_sessions", "Live WebSocket sessions", registry=r)
        self.session_fps = Gauge("rendasunder_session_fps", "Frames per second sent to a session",
                                 ["session"], registry=r)
        self.worker_project_ms = Gauge("rendasunder_worker_project_ms",
                                       "Last frame's projection time per worker", ["worker"], registry=r)
        self.load_balance = Gauge("rendasunder_load_balance",
                                  "Last frame's measured load balance (mean/max worker time)", registry=r)
        self.bytes_moved = Counter("rendasunder_bytes_moved", "Bytes moved between workers",
                                   ["kind"], registry=r)
        self.errors = Counter("rendasunder_errors", "Errors answered, by code", ["code"], registry=r)
        self.rung_psnr = Gauge("rendasunder_rung_psnr_db",
                               "What a rung's moving frames look like: footprint PSNR against the "
                               "still frame of their camera, as learned", ["dataset", "rung"], registry=r)

    def frame(self, kind: str, seconds: float, stats) -> None:
        self.frames.labels(kind).inc()
        self.latency.labels(kind).observe(seconds)
        for w in stats.workers:
            self.worker_project_ms.labels(str(w.worker)).set(w.project_ms)
        self.load_balance.set(stats.measured_balance)
        self.bytes_moved.labels("tile").inc(stats.tile_bytes)
        self.bytes_moved.labels("brick").inc(stats.brick_bytes)

    def text(self) -> bytes:
        return generate_latest(self.registry)
