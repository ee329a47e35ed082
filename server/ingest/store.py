"""The brick store of FORMAT.md, written a Z-slab of CHUNK slices at a time.

Level 0 comes from the source through the rescale; each coarser level is computed from the level
file just written, read back a slab (plus the filter's one-slice halo) at a time. Chunk rows are
written in file order, so the sha256 is taken on the way out, and each row's ranges wait only for
the first slice of the next row. A label map's coarser levels pick voxels instead of filtering
them (an average of two ids is a third id).
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from .rescale import Rescale
from .sources import Volume

FORMAT = "rendasunder-store/1"
CHUNK = 32
MAX_LEVELS = 6
HISTOGRAM_BINS = 256
_BLOCK_VOXELS = 4 << 20  # the filter works on blocks of about this many coarse voxels

Progress = Callable[[str], None]  # called once per slab written, with the stage name


def level_dims(dims: tuple[int, int, int]) -> list[tuple[int, int, int]]:
    """dims_{k+1} = ceil((dims_k - 1) / 2) + 1, until the largest axis is <= CHUNK or 6 levels."""
    out = [tuple(dims)]
    while max(out[-1]) > CHUNK and len(out) < MAX_LEVELS:
        out.append(tuple(math.ceil((d - 1) / 2) + 1 for d in out[-1]))
    return out


def slabs(z: int) -> int:
    return -(-z // CHUNK)


def _window_reduce(a: np.ndarray, axis: int, fn: np.ufunc) -> np.ndarray:
    """fn over the windows [c*C, c*C + C] (clamped) along an axis: one result per chunk."""
    a = np.moveaxis(a, axis, 0)
    n = a.shape[0]
    nc = slabs(n)
    padded = np.concatenate([a, np.repeat(a[-1:], nc * CHUNK - n, axis=0)]) if nc * CHUNK > n else a
    out = fn.reduce(padded.reshape(nc, CHUNK, *a.shape[1:]), axis=1)
    if nc > 1:  # each window's extra voxel: the first of the next chunk
        out[:-1] = fn(out[:-1], a[CHUNK::CHUNK][: nc - 1])
    return np.moveaxis(out, 0, axis)


class LevelWriter:
    """One level's .chunks and .ranges files, fed slabs [z, y, x] of CHUNK slices (the last may be
    fewer) in order."""

    def __init__(self, folder: Path, k: int, dims: tuple[int, int, int], dtype: np.dtype,
                 histogram: bool = False):
        self.file, self.ranges_file = f"level{k}.chunks", f"level{k}.ranges"
        self.dims, self.dtype = dims, np.dtype(dtype)
        x, y, _ = dims
        self.nc = (slabs(x), slabs(y))
        self._chunks = open(folder / self.file, "wb")
        self._ranges = open(folder / self.ranges_file, "wb")
        self._sha = hashlib.sha256()
        self._buf = np.zeros((CHUNK, self.nc[1] * CHUNK, self.nc[0] * CHUNK), self.dtype)
        self._pending: np.ndarray | None = None
        self.counts = np.zeros(1 << (8 * self.dtype.itemsize), np.int64) if histogram else None

    def add(self, slab: np.ndarray) -> None:
        assert slab.dtype == self.dtype and slab.shape[1:] == self.dims[1::-1]
        if self._pending is not None:
            self._write(self._pending, slab[:1])
        self._pending = slab

    def close(self) -> str:
        """Flushes the last slab; returns the sha256 of the .chunks file."""
        if self._pending is not None:
            self._write(self._pending, None)
            self._pending = None
        self._chunks.close()
        self._ranges.close()
        return self._sha.hexdigest()

    def abort(self) -> None:
        self._chunks.close()
        self._ranges.close()

    def _write(self, slab: np.ndarray, next_slice: np.ndarray | None) -> None:
        nz, y, x = slab.shape
        buf = self._buf
        if nz < CHUNK:
            buf[nz:] = 0
        buf[:nz, :y, :x] = slab
        ncx, ncy = self.nc
        rows = np.ascontiguousarray(
            buf.reshape(CHUNK, ncy, CHUNK, ncx, CHUNK).transpose(1, 3, 0, 2, 4))  # (j, i, z, y, x)
        self._chunks.write(rows.data)
        self._sha.update(rows.data)

        ext = slab if next_slice is None else np.concatenate([slab, next_slice])
        lo, hi = ext.min(axis=0), ext.max(axis=0)
        for axis in (0, 1):
            lo, hi = _window_reduce(lo, axis, np.minimum), _window_reduce(hi, axis, np.maximum)
        self._ranges.write(np.stack([lo, hi], axis=-1).astype("<u2").tobytes())

        if self.counts is not None:
            for k in range(nz):
                self.counts += np.bincount(slab[k].ravel(), minlength=self.counts.size)


def read_slices(path: Path, dims: tuple[int, int, int], dtype: np.dtype, z0: int, z1: int) -> np.ndarray:
    """Slices [z0, z1) of a level file, as [z, y, x]."""
    x, y, z = dims
    ncx, ncy, ncz = slabs(x), slabs(y), slabs(z)
    mm = np.memmap(path, dtype=dtype, mode="r", shape=(ncz, ncy, ncx, CHUNK, CHUNK, CHUNK))
    k0, k1 = z0 // CHUNK, (z1 - 1) // CHUNK + 1
    rows = mm[k0:k1].transpose(0, 3, 1, 4, 2, 5).reshape((k1 - k0) * CHUNK, ncy * CHUNK, ncx * CHUNK)
    out = rows[z0 - k0 * CHUNK:z1 - k0 * CHUNK, :y, :x].copy()
    del mm
    return out


def _filter(a: np.ndarray, axis: int, base: int, n_fine: int, start: int, count: int) -> np.ndarray:
    """Coarse samples start..start+count-1 along an axis: (v[2i-1] + 2 v[2i] + v[2i+1]) / 4 with
    fine indices clamped to [0, n_fine); `a` holds fine samples base.. along that axis. Strided
    slices for the interior, the clamped ends one by one."""
    def at(sel) -> tuple:
        return (slice(None),) * axis + (sel,)

    shape = list(a.shape)
    shape[axis] = count
    out = np.empty(shape, np.float32)
    first = 1 if start == 0 else 0                                     # 2i - 1 < 0
    last = count if 2 * (start + count - 1) + 1 <= n_fine - 1 else count - 1  # 2i + 1 beyond
    if last > first:
        left, n = 2 * (start + first) - 1 - base, last - first
        o = out[at(slice(first, last))]
        np.multiply(a[at(slice(left + 1, left + 1 + 2 * n, 2))], 2, out=o, dtype=np.float32)
        o += a[at(slice(left, left + 2 * n, 2))]
        o += a[at(slice(left + 2, left + 2 + 2 * n, 2))]
    for j in {0, count - 1} - set(range(first, last)):
        i = 2 * (start + j)
        l, c, r = (min(max(i + d, 0), n_fine - 1) - base for d in (-1, 0, 1))
        o = out[at(slice(j, j + 1))]
        np.multiply(a[at(slice(c, c + 1))], 2, out=o, dtype=np.float32)
        o += a[at(slice(l, l + 1))]
        o += a[at(slice(r, r + 1))]
    out *= 0.25
    return out


def _fine_span(start: int, count: int, n_fine: int) -> tuple[int, int]:
    """The fine indices [lo, hi) that coarse samples start..start+count-1 read."""
    return max(0, 2 * start - 1), min(n_fine, 2 * (start + count - 1) + 2)


def coarse_slabs(path: Path, fine: tuple[int, int, int], coarse: tuple[int, int, int],
                 dtype: np.dtype) -> Iterator[np.ndarray]:
    """The next level, a slab of CHUNK coarse slices at a time, in y-blocks to bound memory."""
    fx, fy, fz = fine
    cx, cy, cz = coarse
    block_rows = max(1, _BLOCK_VOXELS // (CHUNK * cx))
    for s in range(slabs(cz)):
        z0, nz = s * CHUNK, min(CHUNK, cz - s * CHUNK)
        lo, hi = _fine_span(z0, nz, fz)
        f = read_slices(path, fine, dtype, lo, hi)
        out = np.empty((nz, cy, cx), dtype)
        for y0 in range(0, cy, block_rows):
            ny = min(block_rows, cy - y0)
            ylo, yhi = _fine_span(y0, ny, fy)
            v = _filter(f[:, ylo:yhi], 0, lo, fz, z0, nz)
            v = _filter(v, 1, ylo, fy, y0, ny)
            v = _filter(v, 2, 0, fx, 0, cx)
            v += 0.5
            out[:, y0:y0 + ny] = np.floor(v, out=v)
        yield out


def picked_slabs(path: Path, fine: tuple[int, int, int], coarse: tuple[int, int, int],
                 dtype: np.dtype) -> Iterator[np.ndarray]:
    """A label map's next level, a slab of CHUNK coarse slices at a time: coarse voxel i is fine
    voxel 2i (clamped to the fine grid), so it holds only ids the fine level holds."""
    picks = [np.minimum(2 * np.arange(c), f - 1) for f, c in zip(fine, coarse)]  # x, y, z
    for s in range(slabs(coarse[2])):
        zs = picks[2][s * CHUNK:(s + 1) * CHUNK]
        f = read_slices(path, fine, dtype, int(zs[0]), int(zs[-1]) + 1)
        yield f[np.ix_(zs - zs[0], picks[1], picks[0])]


def histogram(counts: np.ndarray) -> tuple[int, list[int]]:
    """value_max (the largest value present) and 256 bins over [0, value_max + 1)."""
    present = np.flatnonzero(counts)
    value_max = int(present[-1]) if present.size else 0
    values = np.arange(value_max + 1)
    bins = np.zeros(HISTOGRAM_BINS, np.int64)
    np.add.at(bins, values * HISTOGRAM_BINS // (value_max + 1), counts[:value_max + 1])
    return value_max, bins.tolist()


def write_store(volume: Volume, rescale: Rescale, folder: Path, name: str,
                progress: Progress = lambda stage: None, labels: bool = False) -> dict:
    """Every level file, then meta.json (returned), into `folder`; `labels`: of a label map."""
    dims_all = level_dims(volume.dims)
    dtype = rescale.dtype
    levels = []
    for k, dims in enumerate(dims_all):
        writer = LevelWriter(folder, k, dims, dtype, histogram=k == 0)
        try:
            if k == 0:
                source = (rescale.apply(volume.read(z, min(z + CHUNK, dims[2])))
                          for z in range(0, dims[2], CHUNK))
            else:
                coarser = picked_slabs if labels else coarse_slabs
                source = coarser(folder / levels[-1]["file"], dims_all[k - 1], dims, dtype)
            for slab in source:
                writer.add(slab)
                progress(f"level {k}")
            sha = writer.close()
        except BaseException:
            writer.abort()
            raise
        if k == 0:
            counts = writer.counts
        levels.append({"dims": list(dims), "spacing_mm": [s * 2**k for s in volume.spacing],
                       "file": writer.file, "ranges": writer.ranges_file, "sha256": sha})

    value_max, bins = histogram(counts)
    meta = {
        "format": FORMAT, "name": name, "dims": list(volume.dims), "dtype": dtype.name,
        "spacing_mm": list(volume.spacing), "chunk": CHUNK, "levels": levels,
        "value_max": value_max,
        "histogram": {"bins": HISTOGRAM_BINS, "range": [0, value_max + 1], "counts": bins},
        "kind": "labels" if labels else "scalar",
        "rescale": rescale.record(volume),
        "orientation": {"frame": volume.frame, "axes": volume.axes, "direction": volume.direction,
                        "origin_mm": list(volume.origin)},
        "source": {"format": volume.format, "files": volume.files},
    }
    if labels:
        meta["labels"] = np.flatnonzero(counts).tolist()
    if volume.modality:
        meta["modality"] = volume.modality
    (folder / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta


def total_steps(dims: tuple[int, int, int]) -> int:
    return sum(slabs(d[2]) for d in level_dims(dims))
