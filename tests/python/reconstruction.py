"""How the browser client draws a frame smaller than its canvas (client-web/src/frame-plane.ts),
on the CPU: the reference its shader is tested against (test_client_upsampling.py) and what
bench/motion.py scores a moving frame by."""
from __future__ import annotations

import numpy as np


def _resample(image: np.ndarray, width: int, height: int, taps) -> np.ndarray:
    """`image` (h x w x 3 float) at width x height, separably: texel centres at half-pixel
    offsets, indices clamped to the edge; `taps(t)` gives (first tap's offset, weights)."""
    out = image
    for axis, n_out in ((1, width), (0, height)):
        n_in = out.shape[axis]
        pos = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
        base = np.floor(pos)
        first, weights = taps(pos - base)
        shape = [-1 if i == axis else 1 for i in range(3)]
        acc = np.zeros_like(np.take(out, np.zeros(n_out, int), axis))
        for j, w in enumerate(weights):
            index = np.clip(base.astype(int) + first + j, 0, n_in - 1)
            acc += np.take(out, index, axis) * w.reshape(shape)
        out = acc
    return out


def _catmull_rom_taps(t):
    t2, t3 = t * t, t * t * t
    return -1, ((-t3 + 2 * t2 - t) / 2, (3 * t3 - 5 * t2 + 2) / 2, (-3 * t3 + 4 * t2 + t) / 2, (t3 - t2) / 2)


def catmull_rom(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """The client's filter: Catmull-Rom on the bytes as they are (sRGB-encoded), clamped."""
    out = _resample(image.astype(np.float64) / 255, width, height, _catmull_rom_taps)
    return np.rint(np.clip(out, 0, 1) * 255).astype(np.uint8)


def bilinear_in_linear_light(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """The old path: an sRGB texture with linear filtering, which WebGL filters in linear light."""
    c = image.astype(np.float64) / 255
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    out = np.clip(_resample(linear, width, height, lambda t: (0, (1 - t, t))), 0, 1)
    srgb = np.where(out <= 0.0031308, out * 12.92, 1.055 * out ** (1 / 2.4) - 0.055)
    return np.rint(srgb * 255).astype(np.uint8)
