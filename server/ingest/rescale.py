"""From source values to the stored 8 or 16 bits, one linear map for the whole volume:
v = round(clip((x - lo) / (hi - lo), 0, 1) * value_max), rounding halves up.

lo and hi come from, in order: --window; the DICOM window (after RescaleSlope/Intercept); none
at all for uint8 data stored as 8 bits; else the 0.5 and 99.5 percentiles of a sample of slices.

A label map (--labels) is never rescaled: its ids are copied unchanged, in 8 bits where every id
fits them, else 16 (labels()).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .sources import InputError, Volume

PERCENTILES = (0.5, 99.5)
SAMPLE_VOXELS = 16 << 20  # the percentiles come from whole slices spread over Z, about this many voxels
MAX_LABEL_ID = 65535
LABEL_SLAB = 32  # slices a label map's ids are checked in, as the store writes them


@dataclass
class Rescale:
    method: str      # none | dicom-window | percentile | range
    lo: float
    hi: float
    bits: int

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.uint8 if self.bits == 8 else "<u2")

    @property
    def value_max(self) -> int:
        return (1 << self.bits) - 1

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Source values [z, y, x] to stored voxels, a slice at a time to bound the float64 temporaries."""
        if self.method == "none":  # uint8 as it is, or label ids checked to fit (labels())
            return np.ascontiguousarray(x, self.dtype)
        out = np.empty(x.shape, self.dtype)
        for k in range(x.shape[0]):
            t = np.asarray(x[k], np.float64) - self.lo
            t /= self.hi - self.lo  # divided, as the formula says: ties round the same way
            np.clip(t, 0, 1, out=t)
            t *= self.value_max
            t += 0.5
            np.floor(t, out=t)
            np.nan_to_num(t, copy=False, nan=0.0)
            out[k] = t
        return out

    def record(self, volume: Volume) -> dict:
        out = {"method": self.method, "source_dtype": volume.source_dtype}
        if self.method == "none":
            out.update(lo=0.0, hi=float(self.value_max), formula="v = x")
        else:
            out.update(lo=self.lo, hi=self.hi,
                       formula=f"v = round(clip((x - lo) / (hi - lo), 0, 1) * {self.value_max})")
        if self.method == "percentile":
            out["percentiles"] = list(PERCENTILES)
        out.update(volume.scaling)
        return out


def label_slabs(volume: Volume, bits: int | None) -> list[int]:
    """The first slices of the slabs labels() reads to check a label map's ids: none where the
    source type holds only ids that fit (uint8; uint16 stored as 16 bits)."""
    dtype = volume.read(0, 1).dtype
    if dtype == np.uint8 or (dtype == np.uint16 and bits == 16):
        return []
    return list(range(0, volume.dims[2], LABEL_SLAB))


def labels(volume: Volume, bits: int | None, on_slab=None) -> Rescale:
    """A label map's ids copied unchanged, in `bits` or, where not given, in 8 bits if every id
    fits, else 16. Every value must be an id: an integer 0..65535 (a float source's too)."""
    top, z = 0, volume.dims[2]
    starts = label_slabs(volume, bits)
    for i, z0 in enumerate(starts):
        v = volume.read(z0, min(z, z0 + LABEL_SLAB))
        bad = ~np.isfinite(v) | (v != np.floor(v)) if v.dtype.kind == "f" else np.zeros(v.shape, bool)
        bad |= (v < 0) | (v > MAX_LABEL_ID)
        if bad.any():
            k, y, x = (int(c[0]) for c in np.nonzero(bad))
            raise InputError(f"{volume.name}: --labels: voxel ({x}, {y}, {z0 + k}) is "
                             f"{v[k, y, x].item()!r}, not a label id (an integer 0..{MAX_LABEL_ID})")
        top = max(top, int(v.max()))
        if on_slab:
            on_slab(i + 1, len(starts))
    chosen = bits or (8 if top <= 255 else 16)
    if top >= 1 << chosen:
        raise InputError(f"{volume.name}: --labels: label id {top} does not fit in --bits {chosen} "
                         "(use --bits 16, or leave --bits out)")
    return Rescale("none", 0.0, float((1 << chosen) - 1), chosen)


def sample_slices(volume: Volume) -> list[int]:
    x, y, z = volume.dims
    n = max(1, min(z, SAMPLE_VOXELS // (x * y)))
    return sorted(set(np.linspace(0, z - 1, n).round().astype(int).tolist()))


def choose(volume: Volume, bits: int, window: tuple[float, float] | None, on_slice=None) -> Rescale:
    """on_slice(i, n) is told of each sampled slice (for the progress bar)."""
    if window is not None:
        lo, hi = (float(v) for v in window)
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise InputError(f"--window {lo} {hi}: needs finite LO < HI")
        return Rescale("range", lo, hi, bits)
    if volume.window is not None:
        return Rescale("dicom-window", *volume.window, bits)
    if bits == 8 and volume.read(0, 1).dtype == np.uint8:
        return Rescale("none", 0.0, 255.0, bits)
    zs = sample_slices(volume)
    parts = []
    for i, z in enumerate(zs):
        s = np.asarray(volume.read(z, z + 1), np.float64).ravel()
        parts.append(s[np.isfinite(s)])
        if on_slice:
            on_slice(i + 1, len(zs))
    sample = np.concatenate(parts)
    if sample.size == 0:
        raise InputError(f"{volume.name}: no finite voxel values")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lo, hi = (float(v) for v in np.percentile(sample, PERCENTILES))
    if not hi > lo:  # a (nearly) constant volume
        lo, hi = float(sample.min()), float(sample.max())
        if not hi > lo:
            hi = lo + 1.0
    return Rescale("percentile", lo, hi, bits)
