"""The datasets a gateway offers: the folders of its data directory that hold a meta.json.

The dataset id is the folder name, as for the coordinator; folders starting with '.' (an
ingestion in progress) are never datasets. Two layouts (server/ingest/FORMAT.md):

- plain raw: meta.json is read the way the core's read_meta reads it (raw_file, dims, dtype
  uint8|uint16, spacing_mm or spacing). The value histogram is computed once per dataset, from at
  most ~16 M voxels spread over the whole volume.
- the brick store (`"format": "rendasunder-store/1"`, written by rendasunder-ingest): no raw file;
  the histogram and value_max come from meta.json.

Each dataset also has a first view. One with an anatomical orientation (meta.json's
`orientation.axes`, FORMAT.md) is seen from the front, superior up, and orbits about its superior
axis; otherwise by the one rule for it (`Dataset.is_ct`): a CT is shown with the bone preset and
z up, anything else in grayscale with y up.

A dataset is a scalar volume or a label map (`"kind": "labels"` with `"labels": [ids present]`, or
a "labels" list alone, as ../shared/data's frog has): a label map is shown with the labels preset
and shading on.
"""
from __future__ import annotations

import json
import math
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import cameras
from .core_defaults import Orbit
from .domain import Camera
from .errors import ApiError, invalid
from .protocol import render

# A folder name, never a path; matched whole (fullmatch: `$` would let a trailing newline in).
ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}")
HISTOGRAM_BINS = 256
STORE_FORMAT = "rendasunder-store/1"
_HISTOGRAM_SAMPLES = 16 << 20
# The core's limits (server/core/volume.cpp: kMaxDim, kMaxVoxels and the chunk rule), so that a
# dataset listed here is one the cluster loads.
MAX_DIM = 1 << 15
MAX_VOXELS = 1 << 36
MAX_CHUNK = 1024
KINDS = ("scalar", "labels")
# An orientation code names, for +x, +y, +z in turn, one letter of each pair (FORMAT.md); the
# second letter of a pair is the first's opposite.
_AXIS_PAIRS = ("LR", "PA", "IS")


def check_id(value: str, what: str) -> str:
    if not ID.fullmatch(value) or ".." in value:
        raise invalid(f"{what} '{value[:64]}' is not a valid id (letters, digits, _ . -)")
    return value


@dataclass
class Dataset:
    id: str
    dims: tuple[int, int, int]
    spacing: tuple[float, float, float]
    bits: int
    raw: Path | None       # None for a brick store
    bytes: int
    modality: str = ""
    _histogram: list[int] | None = None
    stored_value_max: int | None = None  # a brick store's value_max
    level0: Path | None = None  # a brick store's full-resolution chunk file
    chunk: int = 0              # and its chunk edge, in voxels
    axes: str | None = None     # the anatomical orientation code ("RAS", "LPS"...), if known
    labels: list[int] | None = None  # a label map's ids present, in order; None: a scalar volume

    @property
    def value_max(self) -> int:
        return (1 << self.bits) - 1 if self.stored_value_max is None else self.stored_value_max

    @property
    def is_ct(self) -> bool:
        """A dataset whose id contains "ct" is a CT: scanned head to foot along z, so z is up."""
        return "ct" in self.id.lower()

    @property
    def kind(self) -> str:
        return "scalar" if self.labels is None else "labels"

    @property
    def default_preset(self) -> str:
        if self.labels is not None:
            return "labels"
        return "bone" if self.is_ct else "grayscale"

    @property
    def default_shading(self) -> bool:
        """Label maps are seen by the shading of their labels' boundaries; scalars unshaded."""
        return self.labels is not None

    def anatomical(self, letter: str) -> np.ndarray:
        """The unit vector of the volume frame that points to the anatomical direction `letter`
        (one of LRPAIS) by the orientation code."""
        for pair in _AXIS_PAIRS:
            if letter in pair:
                axis = next(i for i, c in enumerate(self.axes) if c in pair)
                v = np.zeros(3)
                v[axis] = 1.0 if self.axes[axis] == letter else -1.0
                return v
        raise ValueError(f"{letter!r} is no anatomical direction")

    def orbit(self, azimuth: float, elevation: float, distance: float, fov: float = 30.0) -> Camera:
        """The core's orbit camera; with an orientation, the same angles in the anatomical frame:
        azimuth about superior from anterior towards left, elevation towards superior."""
        if not self.axes:
            return cameras.orbit(self.box(), azimuth, elevation, distance, fov)
        left, sup, ant = (self.anatomical(c) for c in "LSA")
        az, el = math.radians(azimuth), math.radians(elevation)
        direction = math.cos(el) * (math.sin(az) * left + math.cos(az) * ant) + math.sin(el) * sup
        up = math.cos(el) * sup - math.sin(el) * (math.sin(az) * left + math.cos(az) * ant)
        lo, hi = self.box()
        centre = (lo + hi) / 2
        eye = centre + direction * distance * 0.5 * np.linalg.norm(hi - lo)
        return cameras.make(eye, centre, up, fov)

    def default_camera(self, orbit: Orbit) -> Camera:
        """With an orientation, the anterior view, superior up. Otherwise the core's orbit camera
        with y up; for a CT the same view with the y and z of the eye's offset from the centre
        exchanged, and z up."""
        if self.axes:
            return self.orbit(0.0, 0.0, orbit.distance)
        c = cameras.orbit(self.box(), orbit.azimuth, orbit.elevation, orbit.distance)
        if not self.is_ct:
            return c.model_copy(update={"up": (0.0, 1.0, 0.0)})
        (ex, ey, ez), (mx, my, mz) = c.eye, c.center
        return c.model_copy(update={"eye": (ex, my + ez - mz, mz + ey - my), "up": (0.0, 0.0, 1.0)})

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the first and last voxel centres (the core's VolumeBox)."""
        hi = (np.array(self.dims, float) - 1) * np.array(self.spacing, float)
        return np.zeros(3), hi

    def histogram(self) -> list[int]:
        """Counts of voxel values in HISTOGRAM_BINS equal bins over [0, value_max]."""
        if self._histogram is None:
            dtype = np.uint8 if self.bits == 8 else np.dtype("<u2")
            v = np.memmap(self.raw, dtype=dtype, mode="r", shape=self.dims[::-1])
            stride = max(1, math.ceil((v.size / _HISTOGRAM_SAMPLES) ** (1 / 3)))
            sample = np.asarray(v[::stride, ::stride, ::stride]).ravel()
            counts, _ = np.histogram(sample, bins=HISTOGRAM_BINS, range=(0, self.value_max + 1))
            self._histogram = (counts * stride**3).astype(int).tolist()
        return self._histogram

    def summary(self) -> dict:
        out = {"id": self.id, "dims": list(self.dims), "spacing": list(self.spacing),
               "bits": self.bits, "bytes": self.bytes, "modality": self.modality, "kind": self.kind}
        if self.labels is not None:
            out["labels"] = self.labels
        return out

    def details(self, orbit: Orbit) -> dict:
        """What GET /api/v1/datasets says of it; `orbit` is the core's first view."""
        lo, hi = self.box()
        return {**self.summary(), "value_max": self.value_max,
                "box": {"lo": lo.tolist(), "hi": hi.tolist()},
                "histogram": {"bins": HISTOGRAM_BINS, "range": [0, self.value_max + 1],
                              "counts": self.histogram()},
                "default_preset": self.default_preset, "default_shading": self.default_shading,
                "orientation": self.axes,
                "default_camera": self.default_camera(orbit).model_dump(include={"eye", "center", "up", "fov"})}


def read_dataset(folder: Path) -> Dataset:
    """One dataset from its folder, or a ValueError naming what is wrong with its meta.json."""
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{meta_path}: {e}")
    except RecursionError:  # JSON nested deeper than the parser's stack
        raise ValueError(f"{meta_path}: nested too deeply to be a meta.json")
    store = isinstance(meta, dict) and meta.get("format") == STORE_FORMAT
    if not isinstance(meta, dict) or not (store or isinstance(meta.get("raw_file"), str)):
        raise ValueError(f"{meta_path}: missing string 'raw_file'")
    dims = meta.get("dims")
    if not (isinstance(dims, list) and len(dims) == 3 and all(_is_int(d) for d in dims)):
        raise ValueError(f"{meta_path}: 'dims' must be an array of 3 integers")
    if not all(2 <= d <= MAX_DIM for d in dims) or math.prod(dims) > MAX_VOXELS:
        raise ValueError(f"{meta_path}: dims {dims[0]}x{dims[1]}x{dims[2]}: each must be between 2"
                         f" and {MAX_DIM}, and at most 2^36 voxels in all")
    dtype = meta.get("dtype", "uint8")
    bits = {"uint8": 8, "uint16": 16}.get(dtype) if isinstance(dtype, str) else None
    if bits is None:
        raise ValueError(f"{meta_path}: unsupported dtype {json.dumps(dtype)[:32]} (uint8 or uint16)")
    spacing = meta.get("spacing_mm", meta.get("spacing", [1, 1, 1]))
    if not (isinstance(spacing, list) and len(spacing) == 3 and
            all(isinstance(s, (int, float)) and s > 0 and math.isfinite(s) for s in spacing)):
        raise ValueError(f"{meta_path}: spacing must be 3 positive numbers")
    expected = dims[0] * dims[1] * dims[2] * bits // 8
    axes, labels = _axes(meta, meta_path), _labels(meta, meta_path, bits)
    if store:
        ds = _store_dataset(folder, meta, tuple(dims), tuple(float(s) for s in spacing), bits,
                            expected)
        ds.axes, ds.labels = axes, labels
        return ds
    raw = folder / meta["raw_file"]
    size = raw.stat().st_size if raw.exists() else -1
    if size != expected:
        raise ValueError(f"{raw}: {size} bytes on disk, {expected} expected from dims and dtype"
                         if size >= 0 else f"{raw}: missing")
    return Dataset(folder.name, tuple(dims), tuple(float(s) for s in spacing), bits, raw, expected,
                   str(meta.get("modality", "")), axes=axes, labels=labels)


def _labels(meta: dict, meta_path: Path, bits: int) -> list[int] | None:
    """A label map's ids (`kind` "labels", or a "labels" list without a kind), or None."""
    kind, ids = meta.get("kind"), meta.get("labels")
    if kind is not None and kind not in KINDS:
        raise ValueError(f"{meta_path}: 'kind' must be \"scalar\" or \"labels\", not "
                         f"{json.dumps(kind)[:32]}")
    if kind == "scalar" or (kind is None and ids is None):
        return None
    if not (isinstance(ids, list) and all(_is_int(i) and 0 <= i < (1 << bits) for i in ids)
            and len(set(ids)) == len(ids)):
        raise ValueError(f"{meta_path}: a label map's 'labels' must list its label ids, each once,"
                         f" integers within {bits} bits")
    return sorted(ids)


def _axes(meta: dict, meta_path: Path) -> str | None:
    """`orientation.axes` of either layout, or None where there is none (an orientation given as
    prose, as ../shared/data's are, or the ingester's "unknown" frame)."""
    orientation = meta.get("orientation")
    code = orientation.get("axes") if isinstance(orientation, dict) else None
    if code is None:
        return None
    if not (isinstance(code, str) and len(code) == 3 and
            sorted(i for c in code for i, pair in enumerate(_AXIS_PAIRS) if c in pair) == [0, 1, 2]):
        raise ValueError(f"{meta_path}: 'orientation.axes' must be 3 letters, one of each of L/R, "
                         f"P/A, I/S (such as \"RAS\"), not {json.dumps(code)[:32]}")
    return code


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)  # JSON's true is no number


def _store_dataset(folder: Path, meta: dict, dims, spacing, bits: int, nbytes: int) -> Dataset:
    meta_path = folder / "meta.json"
    levels, hist, value_max = meta.get("levels"), meta.get("histogram"), meta.get("value_max")
    chunk = meta.get("chunk")
    if not (_is_int(chunk) and 2 <= chunk <= MAX_CHUNK and chunk & (chunk - 1) == 0):
        raise ValueError(f"{meta_path}: 'chunk' must be a power of two between 2 and {MAX_CHUNK},"
                         f" not {json.dumps(chunk)[:32]}")
    if not (isinstance(levels, list) and levels and isinstance(levels[0], dict)
            and isinstance(levels[0].get("file"), str)):
        raise ValueError(f"{meta_path}: 'levels' must list the level files")
    if "/" in levels[0]["file"] or levels[0]["file"] in ("", ".", ".."):
        raise ValueError(f"{meta_path}: a level's 'file' must name a file in the dataset folder")
    if not isinstance(value_max, int) or not 0 <= value_max < (1 << bits):
        raise ValueError(f"{meta_path}: 'value_max' must be an integer within {bits} bits")
    counts = hist.get("counts") if isinstance(hist, dict) else None
    if not (isinstance(counts, list) and len(counts) == HISTOGRAM_BINS
            and all(isinstance(c, int) for c in counts)):
        raise ValueError(f"{meta_path}: 'histogram.counts' must be {HISTOGRAM_BINS} integers")
    level0 = folder / levels[0]["file"]
    expected = math.prod(-(-d // chunk) for d in dims) * chunk**3 * bits // 8
    size = level0.stat().st_size if level0.exists() else -1
    if size != expected:
        raise ValueError(f"{level0}: {size} bytes on disk, {expected} expected from dims and chunk"
                         if size >= 0 else f"{level0}: missing")
    return Dataset(folder.name, dims, spacing, bits, None, nbytes, str(meta.get("modality", "")),
                   counts, value_max, level0, chunk)


class Catalogue:
    """Datasets by id, re-read when the data directory changes."""

    def __init__(self, data_dir: Path):
        self.data_dir = data_dir
        self._lock = threading.Lock()
        self._by_id: dict[str, Dataset] = {}
        self._stamps: dict[str, int] = {}  # meta.json's mtime: a replaced dataset is read again
        self._problems: dict[str, str] = {}
        self.refresh()

    def refresh(self) -> None:
        found, stamps, problems = {}, {}, {}
        if self.data_dir.is_dir():
            for folder in sorted(self.data_dir.iterdir()):
                meta = folder / "meta.json"
                if folder.name.startswith(".") or not ID.fullmatch(folder.name) or not meta.exists():
                    continue
                try:
                    stamp = meta.stat().st_mtime_ns
                    old = self._by_id.get(folder.name)
                    same = old is not None and self._stamps.get(folder.name) == stamp
                    found[folder.name] = old if same else read_dataset(folder)
                    stamps[folder.name] = stamp
                except (ValueError, OSError) as e:
                    problems[folder.name] = str(e)
        with self._lock:
            self._by_id, self._stamps, self._problems = found, stamps, problems

    def all(self) -> list[Dataset]:
        with self._lock:
            return list(self._by_id.values())

    def get(self, dataset_id: str) -> Dataset:
        check_id(dataset_id, "dataset")
        with self._lock:
            d = self._by_id.get(dataset_id)
            problem = self._problems.get(dataset_id)
        if d is None:
            self.refresh()
            with self._lock:
                d = self._by_id.get(dataset_id)
                problem = self._problems.get(dataset_id)
        if d is None:
            why = f": {problem}" if problem else ""
            raise ApiError(render.ERROR_CODE_UNKNOWN_DATASET, f"unknown dataset '{dataset_id}'{why}")
        return d
