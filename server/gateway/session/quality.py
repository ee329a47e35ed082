"""What each rung looks like, learned as the session goes (issue 18, item 3). When the user stops,
the full-resolution still frame of the camera the last moving frame showed says how far that
frame was from it: footprint PSNR, over the pixels where either image shows the volume (the black
background would only flatter the figure), the moving frame stretched as the browser draws it.
The ladder (ladder.py) then passes over a rung that looks no better than a cheaper one."""
from __future__ import annotations

import io
import math

import numpy as np
from PIL import Image

from ..domain import Camera, Frame

# A pixel is background when every channel is within this of black: JPEG leaves a few levels of
# noise on black, which would otherwise add near-perfect pixels to the footprint.
BACKGROUND_TOLERANCE = 4
MAX_DB = 99.0  # equal pictures: a finite figure, so that it averages
MAX_PIXELS = 3840 * 2160  # larger still frames are not judged: decoding them costs too much


def footprint_psnr(moving: np.ndarray, still: np.ndarray, tolerance=BACKGROUND_TOLERANCE) -> float:
    """PSNR in dB of `moving` against `still` (H x W x 3 uint8) over the volume's footprint: the
    pixels where either image is not background (black, within `tolerance` in some channel).
    inf when the images agree there, or when neither shows the volume."""
    def shows(image):
        return np.maximum(np.maximum(image[..., 0], image[..., 1]), image[..., 2]) > tolerance
    footprint = shows(moving) | shows(still)
    n = int(np.count_nonzero(footprint))
    if not n:
        return math.inf
    d = moving.astype(np.float32) - still
    mse = float(np.einsum("ijk,ijk->ij", d, d)[footprint].sum(dtype=np.float64)) / (3 * n)
    return math.inf if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


def decode(image: bytes) -> np.ndarray:
    """A PNG or JPEG frame as an H x W x 3 uint8 array."""
    return np.asarray(Image.open(io.BytesIO(image)).convert("RGB"))


def judge(moving: bytes, still: bytes) -> float:
    """The moving frame's footprint PSNR against the still frame of its camera, in dB (at most
    MAX_DB), the moving frame stretched to the still one's size by Catmull-Rom, as the browser's
    reconstruction draws it (PIL's bicubic is Keys' a = -0.5)."""
    s = decode(still)
    m = Image.open(io.BytesIO(moving)).convert("RGB")
    if m.size != (s.shape[1], s.shape[0]):
        m = m.resize((s.shape[1], s.shape[0]), Image.Resampling.BICUBIC)
    return min(footprint_psnr(np.asarray(m), s), MAX_DB)


class QualityProbe:
    """One session's last moving frame, kept until the still frame of its camera comes."""

    def __init__(self):
        self._moving: tuple[Camera, int, bytes] | None = None  # camera, rung, image

    def pair(self, camera: Camera, rung: int, final: bool, accumulate: int,
             frame: Frame) -> tuple[int, bytes, bytes] | None:
        """A frame shown: (the moving frame's rung, its image, the still image) when this is the
        full-resolution still frame of the camera the last moving frame showed; else None."""
        if not final:
            self._moving = (camera, rung, frame.image)
            return None
        moving, self._moving = self._moving, None
        if moving is None or accumulate != 1 or moving[0] != camera:
            return None  # an accumulated frame is finer than the stills the rungs are judged by
        if frame.width * frame.height > MAX_PIXELS:
            return None
        return moving[1], moving[2], frame.image
