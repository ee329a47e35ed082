"""What the REST routes, the WebSocket sessions and the offline jobs share: the configuration,
the core's limits and defaults, the datasets, the presets, the cluster connection, the store,
the flight paths and the metrics, plus the validation of render parameters that every door
applies the same way."""
from __future__ import annotations

import asyncio
import logging
import math
import time

from . import cameras
from .cluster import Cluster
from .config import Config
from .core_defaults import CoreDefaults
from .datasets import Catalogue, Dataset
from .domain import Camera, Clip, ClipBox, Frame, TransferFunction
from .errors import ApiError, invalid
from .flightpaths import FlightPaths
from .lru import LruDict
from .metrics import Metrics
from .protocol import finite_float, render
from .store import Store
from .transfer_functions import Presets, named, to_proto, validate_json

log = logging.getLogger("rendasunder.gateway")

MODES = {"composite": render.MODE_COMPOSITE, "mip": render.MODE_MIP}
# How a sample's value comes from the voxels (ra::Filter): tricubic is a still frame's option.
FILTERS = {"linear": render.FILTER_LINEAR, "tricubic": render.FILTER_TRICUBIC}
RUNG_COST_KINDS = 256  # kinds of frame whose rung costs are kept


def check_clip(clip: Clip) -> Clip:
    if not all(finite_float(v) for v in [*clip.normal, clip.offset]):
        raise invalid("clip plane normal and offset must be finite numbers")
    return clip


def check_clip_box(box: ClipBox) -> ClipBox:
    """Finite corners with min <= max on every axis (the core refuses absurdly far corners)."""
    if not all(finite_float(v) for v in [*box.min, *box.max]):
        raise invalid("clip box corners must be finite numbers")
    for axis, lo, hi in zip("xyz", box.min, box.max):
        if lo > hi:
            raise invalid(f"clip box min must not exceed max (axis {axis}: {lo:g} > {hi:g})")
    return box


class Service:
    def __init__(self, config: Config, cluster: Cluster | None = None):
        """`cluster`: the coordinator connection, made from the configuration when not given."""
        self.config = config
        self.core = CoreDefaults.ask(config.render_binary)
        self.presets = Presets(config.render_binary)
        self.datasets = Catalogue(config.data_dir)
        self.cluster = cluster or Cluster(config.coordinator, config.frame_timeout_s, config.curve_key)
        self.store = Store(config.database)
        self.flightpaths = FlightPaths(self.store, config.flightpath_dir)
        self.metrics = Metrics()
        self.ready = False           # the default dataset has rendered through the cluster
        self.ready_reason = "starting"
        self.sessions: set = set()   # live Session objects
        self.shares: dict = {}       # watch token -> the shared session's Share (session/share.py)
        # Learnt per kind of frame (session/planner.py); clients choose the kinds (every viewport
        # is one), so only the most recently used are kept.
        self.rung_costs: LruDict[tuple, list[float]] = LruDict(RUNG_COST_KINDS)
        self.last_live_frame = 0.0   # time.time() of the last live frame, for the jobs' share
        self._probe: asyncio.Task | None = None

    async def start(self) -> None:
        await self.cluster.start()
        self._probe = asyncio.create_task(self._readiness())

    async def stop(self) -> None:
        if self._probe:
            self._probe.cancel()
        await self.cluster.stop()
        self.store.close()

    async def _readiness(self) -> None:
        """Ready once the default dataset (or the first one) renders a small frame."""
        while True:
            try:
                ds = self.default_dataset()
                o = self.core.orbit
                await self.render(ds, cameras.orbit(ds.box(), o.azimuth, o.elevation, o.distance),
                                  self.settings(64, 48),
                                  self.preset("grayscale", ds), kind="probe", timeout_s=30)
                if not self.ready:
                    log.info("ready: dataset '%s' renders through the cluster", ds.id)
                self.ready, self.ready_reason = True, ""
                await asyncio.sleep(5)
            except ApiError as e:
                self.ready, self.ready_reason = False, e.message
                await asyncio.sleep(0.5)

    def moving_sessions(self) -> int:
        return sum(1 for s in self.sessions if s.moving)

    def default_dataset(self) -> Dataset:
        try:
            return self.datasets.get(self.config.default_dataset)
        except ApiError:
            every = self.datasets.all()
            if not every:
                raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                               f"no datasets in {self.config.data_dir}")
            return every[0]

    # -- validation shared by every door --------------------------------------------------------

    def size(self, width: int | None, height: int | None) -> tuple[int, int]:
        """An image size, the core's default where not given."""
        return self.check_size(self.core.width if width is None else width,
                               self.core.height if height is None else height)

    def check_size(self, width, height) -> tuple[int, int]:
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (width, height)):
            raise invalid("width and height must be integers")
        if width < 1 or height < 1:
            raise invalid(f"image size {width}x{height} must be at least 1x1")
        if width > self.config.max_width or height > self.config.max_height:
            raise ApiError(render.ERROR_CODE_TOO_LARGE,
                           f"image size {width}x{height} exceeds the maximum "
                           f"{self.config.max_width}x{self.config.max_height}")
        return width, height

    def check_accumulate(self, accumulate) -> int:
        limit = self.core.accumulate
        if not isinstance(accumulate, int) or isinstance(accumulate, bool) or not 1 <= accumulate <= limit:
            raise invalid(f"accumulate must be an integer from 1 to {limit}, not {accumulate!r}")
        return accumulate

    @staticmethod
    def check_quality(quality) -> int:
        if not isinstance(quality, int) or isinstance(quality, bool) or not 1 <= quality <= 100:
            raise invalid(f"quality must be an integer from 1 to 100, not {quality!r}")
        return quality

    def settings(self, width: int, height: int, *, step: float | None = None, shading=False,
                 mode: str = "composite", level: int = 0, clip: Clip | None = None,
                 clip_box: ClipBox | None = None, multiresolution=False,
                 filter: str = "linear") -> render.RenderSettings:
        width, height = self.check_size(width, height)
        # The image partition: the cluster traces each worker's band of rows across every brick
        # where every worker holds the dataset (the default replication on 2 workers), and
        # partitions by object where it does not.
        s = render.RenderSettings(width=width, height=height, shading=bool(shading),
                                  resolution_level=level, multiresolution=bool(multiresolution),
                                  partition=render.PARTITION_IMAGE_TILED)
        if mode not in MODES:
            raise invalid(f"mode must be one of {', '.join(MODES)}, not '{str(mode)[:32]}'")
        s.mode = MODES[mode]
        if filter not in FILTERS:
            raise invalid(f"filter must be one of {', '.join(FILTERS)}, not '{str(filter)[:32]}'")
        s.filter = FILTERS[filter]
        if step is not None:
            lo, hi = self.core.step
            if not isinstance(step, (int, float)) or not math.isfinite(step) or not lo <= step <= hi:
                raise invalid(f"step must be between {lo:g} and {hi:g} voxels")
            s.step = float(step)
        if clip is not None:
            check_clip(clip)
            s.clip.normal.x, s.clip.normal.y, s.clip.normal.z = clip.normal
            s.clip.offset = clip.offset
        if clip_box is not None:
            check_clip_box(clip_box)
            s.clip_box.min.x, s.clip_box.min.y, s.clip_box.min.z = clip_box.min
            s.clip_box.max.x, s.clip_box.max.y, s.clip_box.max.z = clip_box.max
        return s

    def preset(self, name: str, ds: Dataset) -> TransferFunction:
        body = self.presets.get(name, ds.bits)
        return TransferFunction(f"preset-{name}-{ds.bits}", 1, to_proto(body))

    def transfer_function(self, tf, ds: Dataset) -> TransferFunction:
        """A preset name or the CLI's JSON form."""
        if tf is None:
            return self.preset("grayscale", ds)
        if isinstance(tf, str):
            return self.preset(tf, ds)
        return named(validate_json(tf, self.core.transfer_function_points))

    async def render(self, ds: Dataset, camera: Camera, settings: render.RenderSettings,
                     tf: TransferFunction, *, png=False, quality=0, session="", kind="snapshot",
                     timeout_s=None, accumulate=1, yields=False) -> Frame:
        t0 = time.perf_counter()
        try:
            frame = await self.cluster.render(ds.id, cameras.to_proto(camera), settings, tf, png=png,
                                              quality=quality, session=session, timeout_s=timeout_s,
                                              accumulate=accumulate, yields=yields)
        except ApiError as e:
            self.metrics.errors.labels(render.ErrorCode.Name(e.code)).inc()
            raise
        if kind != "probe":
            self.metrics.frame(kind, time.perf_counter() - t0, frame.stats)
        return frame
