"""The gateway's flight-path interpolation (cameras.FlightPath), which plays every path: through
each keyframe at its time, smooth between them, clamped outside."""
import math
import sys

import numpy as np
import pytest

from gateway_harness import ROOT

sys.path.insert(0, str(ROOT / "server"))
from gateway.cameras import FlightPath, orbit  # noqa: E402
from gateway.domain import Keyframe  # noqa: E402

BOX = (np.zeros(3), np.full(3, 63.0))  # a 64^3 volume of unit spacing


def orbit_path(n: int, seconds: float) -> list[Keyframe]:
    return [Keyframe(t=seconds * i / (n - 1), camera=orbit(BOX, 360 * i / n, 0, 3))
            for i in range(n)]


def forward(c):
    f = np.subtract(c.center, c.eye)
    return f / np.linalg.norm(f)


def test_it_passes_through_every_keyframe_at_its_time():
    keys = orbit_path(6, 5)
    path = FlightPath(keys)
    for k in keys:
        c = path.at(k.t)
        assert c.eye == pytest.approx(k.camera.eye, abs=1e-6)
        assert forward(c)[0] == pytest.approx(forward(k.camera)[0], abs=1e-6)
    assert path.duration == 5


def test_it_is_smooth_the_eye_stays_near_the_orbit_and_looks_at_the_centre():
    keys = orbit_path(24, 23)
    path = FlightPath(keys)
    centre = np.array(keys[0].camera.center)
    r = np.linalg.norm(np.subtract(keys[0].camera.eye, centre))
    for t in np.arange(0, 23.0001, 0.1):
        c = path.at(float(t))
        # A cubic through 15-degree steps of a circle stays within 1% of its radius.
        assert abs(np.linalg.norm(np.subtract(c.eye, centre)) - r) / r < 0.01
        to_centre = centre - np.array(c.eye)
        assert float(forward(c) @ to_centre) / np.linalg.norm(to_centre) > 0.99


def test_it_clamps_outside_the_path_and_holds_a_single_keyframe():
    keys = orbit_path(3, 2)
    path = FlightPath(keys)
    assert path.at(-1).eye == keys[0].camera.eye
    assert path.at(9).eye == keys[2].camera.eye
    assert FlightPath([keys[1].model_copy(update={"t": 0.0})]).at(0.5).eye == keys[1].camera.eye
    assert math.isfinite(path.at(1.3).fov)
