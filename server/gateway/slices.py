"""Slices (MPR): one plane of a dataset's voxels across an axis, at its native resolution,
coloured by a preset's colour map over a window of values, as PNG or JPEG.

The image is the voxels, one pixel each, never resampled. Its columns run along the lower of the
two in-plane voxel axes and its rows, top to bottom, along the higher (a z plane: x across, y
down; a y plane: x across, z down; an x plane: y across, z down), in the dataset's voxel order.
The two axes' spacing goes with it (the X-Slice-Spacing header), so a client draws it at its
true aspect: width x spacing across by height x spacing down.

The colour map is a transfer-function preset's: its colour points, from its first value to its
last, spread over the window [lo, hi]; values outside the window take the colour at its ends. At
the grayscale preset and the window 0..255 an 8-bit voxel v is the pixel (v, v, v). A client
that places a preset by window and level (client-web's tfeditor) sends the values its first and
last colour points land on, and sees the colours of its 3D view.

A label map's preset (such as `labels`) colours each voxel by its id, exactly: a listed id of
some opacity its colour, any other id (and a hidden one, of opacity 0) black. A window means
nothing to it: one given is checked and unused.

Voxels are read through numpy memmaps, so the gateway holds only the plane: from a brick store
(server/ingest/FORMAT.md) only the chunks the plane crosses; from a raw file the pages it
crosses (for an x plane a byte of every row, which is most of the file, from the page cache once
read). Maps stay open per file, a few files at a time; a plane has at most the gateway's image
size limit of pixels; slicing and encoding run in threads, a few at a time.
"""
from __future__ import annotations

import asyncio
import io
import logging
import math
import os
import threading
from dataclasses import dataclass

import numpy as np
from PIL import Image

from .datasets import Dataset
from .errors import ApiError, invalid
from .lru import LruDict
from .protocol import render

log = logging.getLogger("rendasunder.gateway")

AXES = "xyz"
IMAGE_TYPES = {"png": "image/png", "jpeg": "image/jpeg"}
OPEN_MAPS = 8  # files mapped at once, across datasets
AT_ONCE = 4    # slices being made at once; more are refused as overloaded
PNG_LEVEL = 1  # zlib's fastest: paging through slices wants time more than bytes


@dataclass(frozen=True)
class Plane:
    axis: int   # 0, 1, 2: x, y, z
    index: int  # voxel index along it

    def axes(self) -> tuple[int, int]:
        """The voxel axes of the image's columns and rows."""
        return tuple(a for a in range(3) if a != self.axis)

    def headers(self, ds: Dataset) -> dict[str, str]:
        across, down = self.axes()
        return {"X-Slice-Axis": AXES[self.axis], "X-Slice-Index": str(self.index),
                "X-Slice-Count": str(ds.dims[self.axis]),
                "X-Slice-Position": f"{self.index * ds.spacing[self.axis]:g}",
                "X-Slice-Axes": f"{AXES[across]},{AXES[down]}",
                "X-Slice-Spacing": f"{ds.spacing[across]:g},{ds.spacing[down]:g}"}


def plane(ds: Dataset, axis: str, index: int | None, position: float | None) -> Plane:
    """The plane a request names: by voxel index, or by world position along the axis (the
    nearest voxel's plane), or the middle one."""
    if axis not in ("x", "y", "z"):
        raise invalid(f"axis must be x, y or z, not '{axis[:16]}'")
    a = AXES.index(axis)
    n, s = ds.dims[a], ds.spacing[a]
    if index is not None and position is not None:
        raise invalid("give index or position, not both")
    if position is not None:
        if not math.isfinite(position) or not -0.5 <= position / s <= n - 0.5:
            raise invalid(f"position {position:g} is outside the volume along {axis}: "
                          f"0 to {(n - 1) * s:g}")
        index = min(n - 1, math.floor(position / s + 0.5))
    elif index is None:
        index = n // 2
    if not 0 <= index < n:
        raise invalid(f"index {index} is outside the volume along {axis}: 0 to {n - 1}")
    return Plane(a, index)


def window(text: str | None, colors: list) -> tuple[float, float]:
    """`LO,HI` in voxel values, or the preset's own span where not given."""
    if text is None:
        return float(colors[0][0]), float(colors[-1][0])
    parts = text.split(",")
    try:
        lo, hi = (float(p) for p in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise invalid(f"window must be LO,HI, two finite numbers, not '{text[:32]}'")
    if not lo < hi:
        raise invalid(f"window {lo:g},{hi:g}: LO must be below HI")
    return lo, hi


def colouring(preset: dict, text: str | None) -> tuple[list | dict, tuple[float, float] | None]:
    """What a preset colours a slice with: its colour points and the window they spread over, or
    a label map's colours by id and no window."""
    if "labels" in preset:
        if text is not None:
            window(text, [])  # checked, so that a bad one is refused whatever the preset
        return preset["labels"], None
    return preset["color"], window(text, preset["color"])


def label_map(labels: dict[str, list], bits: int) -> np.ndarray:
    """RGB bytes for every voxel value: each listed label id of some opacity its colour, any
    other id black."""
    lut = np.zeros((1 << bits, 3), np.uint8)
    for key, (r, g, b, a) in labels.items():
        if int(key) < len(lut) and a > 0:
            lut[int(key)] = np.rint(np.clip([r, g, b], 0, 1) * 255)
    return lut


def colour_map(colors: list, lo: float, hi: float, bits: int) -> np.ndarray:
    """RGB bytes for every voxel value: the preset's colour points spread over [lo, hi]."""
    points = np.asarray(colors, float)
    first, last = points[0, 0], points[-1, 0]
    values = np.arange(1 << bits, dtype=float)
    at = first + (values - lo) / (hi - lo) * (last - first)
    rgb = np.stack([np.interp(at, points[:, 0], points[:, c]) for c in (1, 2, 3)], axis=-1)
    return np.rint(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def raw_plane(voxels: np.ndarray, p: Plane) -> np.ndarray:
    """The plane of a raw volume mapped as (z, y, x)."""
    at: list = [slice(None)] * 3
    at[2 - p.axis] = p.index
    return voxels[tuple(at)]


def store_plane(chunks: np.ndarray, dims: tuple[int, int, int], p: Plane) -> np.ndarray:
    """The plane of a brick store's level mapped as (chunk z, y, x, voxel z, y, x): the chunks
    it crosses, each cut at the plane, laid side by side and cropped to the volume."""
    c = chunks.shape[3]
    at: list = [slice(None)] * 6
    at[2 - p.axis], at[5 - p.axis] = divmod(p.index, c)
    cut = chunks[tuple(at)]
    rows, cols = cut.shape[0] * c, cut.shape[1] * c
    across, down = p.axes()
    tiled = cut.transpose(0, 2, 1, 3).reshape(rows, cols)
    return tiled[:dims[down], :dims[across]]


def encode(pixels: np.ndarray, fmt: str, quality: int) -> bytes:
    out = io.BytesIO()
    image = Image.fromarray(pixels, "L" if pixels.ndim == 2 else "RGB")
    if fmt == "png":
        image.save(out, "PNG", compress_level=PNG_LEVEL)
    else:
        image.save(out, "JPEG", quality=quality)
    return out.getvalue()


def make(voxels: np.ndarray, ds: Dataset, p: Plane, colors: list | dict,
         span: tuple[float, float] | None, fmt: str, quality: int) -> bytes:
    """`colors` and `span` as colouring() gives them: colour points over a window, or a label
    map's colours by id (span None)."""
    lut = label_map(colors, ds.bits) if span is None else colour_map(colors, *span, ds.bits)
    plane_voxels = store_plane(voxels, ds.dims, p) if ds.raw is None else raw_plane(voxels, p)
    pixels = lut[np.asarray(plane_voxels)]
    if (lut[:, 0] == lut[:, 1]).all() and (lut[:, 1] == lut[:, 2]).all():
        pixels = pixels[..., 0]  # a grey colour map: one channel, a third of the bytes
    return encode(np.ascontiguousarray(pixels), fmt, quality)


class Slicer:
    """The open voxel maps, a few files at a time, and the slices being made, a few at a time.
    One per process: it bounds the process's open files and slicing threads."""

    def __init__(self, open_maps: int = OPEN_MAPS, at_once: int = AT_ONCE):
        self._maps: LruDict[tuple, np.memmap] = LruDict(open_maps)
        self._slots = threading.BoundedSemaphore(at_once)

    def voxels(self, ds: Dataset) -> np.ndarray:
        """The dataset's full-resolution voxels, mapped. A file replaced since it was mapped
        (another inode, size or time) is mapped again."""
        path = ds.raw if ds.raw is not None else ds.level0
        try:
            st = os.stat(path)
            key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
            if key not in self._maps:
                dtype = np.uint8 if ds.bits == 8 else np.dtype("<u2")
                if ds.raw is not None:
                    shape = ds.dims[::-1]
                else:
                    c = ds.chunk
                    shape = (*(-(-d // c) for d in ds.dims[::-1]), c, c, c)
                self._maps[key] = np.memmap(path, dtype=dtype, mode="r", shape=shape)
            return self._maps[key]
        except (OSError, ValueError) as e:  # gone, or cut short, since the catalogue read it
            log.warning("dataset '%s': cannot map %s: %s", ds.id, path, e)
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise ApiError(render.ERROR_CODE_UNAVAILABLE,
                           f"dataset '{ds.id}': cannot read its voxels ({why})")

    async def image(self, ds: Dataset, p: Plane, colors: list | dict,
                    span: tuple[float, float] | None, fmt: str, quality: int,
                    max_pixels: int) -> bytes:
        across, down = p.axes()
        if ds.dims[across] * ds.dims[down] > max_pixels:
            raise ApiError(render.ERROR_CODE_TOO_LARGE,
                           f"a slice across {AXES[p.axis]} is {ds.dims[across]}x{ds.dims[down]} "
                           f"voxels, more than the gateway's {max_pixels} pixels")
        voxels = self.voxels(ds)
        if not self._slots.acquire(blocking=False):
            raise ApiError(render.ERROR_CODE_OVERLOADED, "too many slices being made at once")

        def work() -> bytes:
            try:
                return make(voxels, ds, p, colors, span, fmt, quality)
            finally:  # here, not in the caller: a request given up on does not stop its thread
                self._slots.release()
        return await asyncio.to_thread(work)
