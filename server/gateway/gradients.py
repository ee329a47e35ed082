"""The histogram of a dataset's gradient magnitude: what the transfer-function panel draws its
gradient-opacity curve over (GET /api/v1/datasets/{id}/gradient-histogram).

The gradient is the renderer's (server/core/raycast.h): central differences of the voxel values
divided by the spacing, so a magnitude is in value per unit of world length, the unit of
"gradient_opacity" in a transfer function. At the volume's faces the difference is one-sided, as
numpy.gradient's. It is taken at a lattice of at most SAMPLES voxels spread evenly over the whole
volume (the same stride on every axis, so the same voxels every time), each with its six
neighbours, read through the memmap the slices use (slices.Slicer): the gateway holds the
samples, never the volume. Small volumes are sampled at every voxel.

The bins span [0, the 99.9th percentile of the magnitudes]: a few sharp edges do not squeeze the
rest into the first bins; larger magnitudes count in the last bin. Counts are of the samples
taken. Each dataset's histogram is kept (a few datasets' worth, keyed by the voxel file's
identity, so a replaced dataset is computed again) and a few are computed at once.
"""
from __future__ import annotations

import asyncio
import math
import os
import threading
from collections.abc import Callable

import numpy as np

from .datasets import Dataset
from .errors import ApiError
from .lru import LruDict
from .protocol import render

BINS = 128
SAMPLES = 1 << 20  # lattice points, at most
TOP_PERCENTILE = 99.9
CACHED = 32  # datasets whose histograms are kept
AT_ONCE = 2  # histograms computed at once; more are refused as overloaded


def lattice(dims: tuple[int, int, int], samples: int = SAMPLES) -> list[np.ndarray]:
    """The voxel indices sampled along x, y and z: every `stride`-th, centred in the volume."""
    stride = max(1, math.ceil((math.prod(dims) / samples) ** (1 / 3)))
    while math.prod(-(-n // stride) for n in dims) > samples:
        stride += 1
    return [np.arange((n - 1) % stride // 2, n, stride) for n in dims]


def gather(voxels: np.ndarray, ds: Dataset, xs, ys, zs) -> np.ndarray:
    """The voxels at the grid xs by ys by zs, as float32 indexed (z, y, x): from a raw volume
    mapped as (z, y, x) or a brick store's level mapped as (chunk z, y, x, voxel z, y, x)."""
    if ds.raw is not None:
        return voxels[np.ix_(zs, ys, xs)].astype(np.float32)
    c = ds.chunk
    z, y, x = zs[:, None, None], ys[None, :, None], xs[None, None, :]
    return voxels[z // c, y // c, x // c, z % c, y % c, x % c].astype(np.float32)


def magnitudes(voxels: np.ndarray, ds: Dataset, samples: int = SAMPLES) -> np.ndarray:
    """Gradient magnitudes at the lattice's voxels, in value per unit length."""
    at = lattice(ds.dims, samples)
    squared = np.zeros([len(a) for a in at[::-1]], np.float32)
    for axis in range(3):
        n = ds.dims[axis]
        lo, hi = np.maximum(at[axis] - 1, 0), np.minimum(at[axis] + 1, n - 1)
        step = ((hi - lo) * ds.spacing[axis]).astype(np.float32)
        below, above = list(at), list(at)
        below[axis], above[axis] = lo, hi
        d = gather(voxels, ds, *above) - gather(voxels, ds, *below)
        shape = [1, 1, 1]
        shape[2 - axis] = -1
        squared += (d / step.reshape(shape)) ** 2
    return np.sqrt(squared).ravel()


def histogram(voxels: np.ndarray, ds: Dataset, samples: int = SAMPLES) -> dict:
    """What the endpoint answers: bins, range and counts (as the value histogram has them), and
    how many samples were counted."""
    m = magnitudes(voxels, ds, samples)
    top = float(np.percentile(m, TOP_PERCENTILE))
    if not top > 0:
        top = float(m.max()) or 1.0  # a flat volume: one bin at 0, over a range of 1
    counts, _ = np.histogram(np.minimum(m, top), bins=BINS, range=(0, top))
    return {"bins": BINS, "range": [0.0, top], "counts": counts.astype(int).tolist(),
            "samples": int(m.size)}


class GradientHistograms:
    """Histograms by dataset, kept, and computed a few at a time in threads. `voxels` maps a
    dataset's full-resolution voxels (slices.Slicer.voxels), raising a coded ApiError when it
    cannot."""

    def __init__(self, voxels: Callable[[Dataset], np.ndarray], cached: int = CACHED,
                 at_once: int = AT_ONCE, samples: int = SAMPLES):
        self._voxels = voxels
        self._kept: LruDict[tuple, dict] = LruDict(cached)
        self._slots = threading.BoundedSemaphore(at_once)
        self._samples = samples

    async def get(self, ds: Dataset) -> dict:
        voxels = self._voxels(ds)
        path = ds.raw if ds.raw is not None else ds.level0
        try:
            st = os.stat(path)
        except OSError as e:
            raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                           f"dataset '{ds.id}': cannot read its voxels ({e.strerror})")
        key = (ds.id, str(path), st.st_ino, st.st_size, st.st_mtime_ns)
        if key in self._kept:
            return self._kept[key]
        if not self._slots.acquire(blocking=False):
            raise ApiError(render.ERROR_CODE_OVERLOADED,
                           "too many gradient histograms being computed at once")

        def work() -> dict:
            try:
                return histogram(voxels, ds, self._samples)
            finally:  # here, not in the caller: a request given up on does not stop its thread
                self._slots.release()
        result = await asyncio.to_thread(work)
        self._kept[key] = result
        return result
