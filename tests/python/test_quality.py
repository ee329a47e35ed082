"""What a moving frame looked like against the still frame of its camera (the session's
quality.py): footprint PSNR of a stretched frame, and which frames are paired."""
from __future__ import annotations

import io
import math
import sys

import numpy as np
from PIL import Image

from gateway_harness import ROOT

sys.path.insert(0, str(ROOT / "server"))
from gateway.cameras import make  # noqa: E402
from gateway.domain import Frame  # noqa: E402
from gateway.protocol import render  # noqa: E402
from gateway.session.quality import MAX_DB, QualityProbe, judge  # noqa: E402


def disk(size: int, fmt: str = "PNG") -> bytes:
    """A shaded disk on black, `size` pixels square."""
    y, x = np.mgrid[:size, :size] / size - 0.5
    v = np.clip(1 - 2.2 * np.hypot(x, y), 0, 1) ** 0.5 * 255
    out = io.BytesIO()
    Image.fromarray(np.dstack([v, 0.6 * v, 0.3 * v]).astype(np.uint8)).save(out, fmt)
    return out.getvalue()


def test_a_smaller_frame_looks_worse_and_an_equal_one_perfect():
    still = disk(256)
    half, quarter = judge(disk(128, "JPEG"), still), judge(disk(64, "JPEG"), still)
    assert 25 < quarter < half < 50, (quarter, half)
    assert judge(still, still) == MAX_DB


def frame(image: bytes) -> Frame:
    return Frame(image, render.IMAGE_FORMAT_PNG, 8, 8, render.FrameStats(), 1.0)


def test_the_still_frame_of_the_last_moving_frames_camera_is_paired_with_it():
    a, b = make((0, 0, 10), (0, 0, 0), (0, 1, 0)), make((0, 0, 12), (0, 0, 0), (0, 1, 0))
    probe = QualityProbe()
    assert probe.pair(a, 7, False, 1, frame(b"moving")) is None
    assert probe.pair(a, 0, True, 1, frame(b"still")) == (7, b"moving", b"still")
    assert probe.pair(a, 0, True, 4, frame(b"mean")) is None  # once, and never an accumulation
    probe.pair(a, 7, False, 1, frame(b"moving"))
    assert probe.pair(b, 0, True, 1, frame(b"still")) is None  # another camera
    probe.pair(a, 7, False, 1, frame(b"moving"))
    assert probe.pair(a, 0, True, 4, frame(b"mean")) is None
    assert probe.pair(a, 0, True, 1, frame(b"still")) is None  # the accumulation used it up
    probe.pair(a, 7, False, 1, frame(b"moving"))
    huge = Frame(b"still", render.IMAGE_FORMAT_PNG, 7680, 4320, render.FrameStats(), 1.0)
    assert probe.pair(a, 0, True, 1, huge) is None  # too costly to decode and judge
    assert not math.isnan(judge(disk(32), disk(32)))
