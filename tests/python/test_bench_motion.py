"""The benchmark of what the user sees (bench/motion.py) compares pictures: PSNR over the volume's
footprint, of a moving frame stretched over the viewport as the browser draws it (bench/common.py).
Synthetic images, answers worked by hand."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from common import stretch  # noqa: E402
from motion import footprint_psnr  # noqa: E402


def pair():
    still = np.zeros((3, 3, 3), np.uint8)
    moving = np.zeros((3, 3, 3), np.uint8)
    still[0, 0] = moving[0, 0] = (100, 100, 100)
    moving[0, 0, 0] = 110                        # off by 10 in one channel
    still[1, 1] = moving[1, 1] = (50, 60, 70)   # the same
    moving[2, 2] = (30, 0, 0)                    # the moving frame only: in the footprint
    moving[0, 2] = (3, 3, 3)                     # JPEG noise on black: background
    return moving, still


def test_psnr_is_over_the_pixels_either_image_shows():
    moving, still = pair()
    # Footprint: (0,0), (1,1), (2,2), 9 values; squared errors 10^2 + 30^2 = 1000.
    assert footprint_psnr(moving, still) == pytest.approx(10 * math.log10(255**2 * 9 / 1000))
    assert footprint_psnr(moving, still) == pytest.approx(27.673, abs=1e-3)


def test_background_does_not_flatter_the_figure():
    moving, still = pair()
    wide = [np.pad(x, ((0, 40), (0, 40), (0, 0))) for x in (moving, still)]
    assert footprint_psnr(*wide) == pytest.approx(footprint_psnr(moving, still))
    # With no tolerance the noise pixel joins the footprint: 12 values, 1000 + 3 * 3^2.
    assert footprint_psnr(moving, still, tolerance=0) == pytest.approx(10 * math.log10(255**2 * 12 / 1027))


def test_no_difference_and_no_volume_are_infinite():
    moving, still = pair()
    assert footprint_psnr(still, still) == math.inf
    black = np.zeros_like(still)
    assert footprint_psnr(black, black) == math.inf


def test_stretch_is_the_clients_catmull_rom_with_texel_centres():
    row = np.array([[[0] * 3, [255] * 3]], np.uint8)  # 1 x 2, stretched to 1 x 4
    # Pixel centres fall at texel positions -0.25, 0.25, 0.75, 1.25. At 0.25 (t = 0.25 past texel
    # 0) the taps on texels -1, 0, 1, 2 (clamped: 0, 0, 255, 255) weigh -0.0703, 0.8672, 0.2266,
    # -0.0234: 0.2031 of 255 is 52; 0.75 is its mirror, 203; the ends clamp to 0 and 255.
    assert stretch(row, 4, 1)[0, :, 0].tolist() == [0, 52, 203, 255]


def test_stretch_to_the_same_size_changes_nothing():
    image = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, axis=2)
    assert np.array_equal(stretch(image, 16, 16), image)
