"""Cameras as the core has them (server/core/camera.h), in numpy: validation, the orbit camera,
flight-path keyframes and their interpolation, and flying with a joystick.

A camera is a dict {"eye", "center", "up": [x, y, z], "fov": degrees, "ortho_height", "near"} in
world units (voxel (i, j, k) at (i*sx, j*sy, k*sz)), exactly the CLI's conventions.
"""
from __future__ import annotations

import json
import math
from bisect import bisect_right
from pathlib import Path

import numpy as np

from .errors import invalid
from .protocol import render


def make(eye, center, up, fov=30.0, ortho_height=0.0, near=0.0) -> dict:
    return {"eye": [float(x) for x in eye], "center": [float(x) for x in center],
            "up": [float(x) for x in up], "fov": float(fov), "ortho_height": float(ortho_height),
            "near": float(near)}


def validate(c: dict) -> dict:
    """The core's validate(Camera): raises an ApiError naming the problem."""
    try:
        eye, center, up = (np.array(c[k], dtype=float) for k in ("eye", "center", "up"))
        fov, ortho, near = (float(c.get(k, d)) for k, d in (("fov", 30), ("ortho_height", 0), ("near", 0)))
    except (KeyError, TypeError, ValueError):
        raise invalid("camera needs eye, center and up as [x, y, z] and a numeric fov")
    if eye.shape != (3,) or center.shape != (3,) or up.shape != (3,):
        raise invalid("camera eye, center and up must be [x, y, z]")
    if not (np.isfinite(eye).all() and np.isfinite(center).all() and np.isfinite(up).all()):
        raise invalid("camera eye, center and up must be finite numbers (got NaN or infinity)")
    if not all(math.isfinite(v) for v in (fov, ortho, near)):
        raise invalid("camera fov, ortho height and near must be finite numbers")
    f = center - eye
    if np.linalg.norm(f) <= 0:
        raise invalid("camera eye and center coincide")
    if np.linalg.norm(np.cross(f, up)) <= 1e-6 * np.linalg.norm(f) * np.linalg.norm(up):
        raise invalid("camera up is zero or parallel to the view direction")
    if ortho < 0:
        raise invalid("orthographic height must be positive")
    if ortho == 0 and not 0 < fov < 180:
        raise invalid("field of view must be between 0 and 180 degrees")
    if near < 0:
        raise invalid("near plane distance must not be negative")
    return make(eye, center, up, fov, ortho, near)


def to_proto(c: dict) -> render.Camera:
    p = render.Camera(fov_deg=c["fov"], ortho_height=c.get("ortho_height", 0), near=c.get("near", 0))
    for name in ("eye", "center", "up"):
        v = getattr(p, name)
        v.x, v.y, v.z = c[name]
    return p


def from_proto(p: render.Camera) -> dict:
    v = lambda q: [q.x, q.y, q.z]  # noqa: E731
    return make(v(p.eye), v(p.center), v(p.up), p.fov_deg, p.ortho_height, p.near)


def orbit(box, azimuth_deg: float, elevation_deg: float, distance: float, fov: float = 30.0) -> dict:
    """The core's orbit_camera: azimuth about +Y from +Z, elevation towards +Y, distance in
    half diagonals of the volume box."""
    lo, hi = box
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    up = np.array([-math.sin(az) * math.sin(el), math.cos(el), -math.cos(az) * math.sin(el)])
    centre = (lo + hi) / 2
    half_diagonal = 0.5 * np.linalg.norm(hi - lo)
    return make(centre + direction * distance * half_diagonal, centre, up, fov)


# ---------------------------------------------------------------------------------------------
# Orientation as unit quaternions (w, x, y, z) of the camera frame [right, up, back].

def _frame(c: dict) -> np.ndarray:
    forward = np.subtract(c["center"], c["eye"])
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, c["up"])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, up, -forward], axis=1)


def _quaternion(m: np.ndarray) -> np.ndarray:
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + u * (b - a)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    return (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)


def _rotate(q_axis: np.ndarray, angle: float) -> np.ndarray:
    axis = q_axis / np.linalg.norm(q_axis)
    s = math.sin(angle / 2)
    return np.array([math.cos(angle / 2), *(axis * s)])


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


# ---------------------------------------------------------------------------------------------
# Flight paths

class FlightPath:
    """Keyframes {"t": seconds, "camera": camera} sorted by time, and the camera at any time:
    positions on a cubic Hermite spline through the keyframes with tangents from their neighbours
    (smooth, through every keyframe at its time), orientation by slerp."""

    def __init__(self, keyframes: list[dict]):
        if not keyframes:
            raise invalid("a flight path needs at least one keyframe")
        self.times = [float(k["t"]) for k in keyframes]
        if any(not math.isfinite(t) or t < 0 for t in self.times):
            raise invalid("keyframe times must be finite and not negative")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise invalid("keyframe times must increase")
        self.cameras = [validate(k["camera"]) for k in keyframes]
        self._eyes = np.array([c["eye"] for c in self.cameras])
        self._dist = np.array([np.linalg.norm(np.subtract(c["center"], c["eye"])) for c in self.cameras])
        self._q = [_quaternion(_frame(c)) for c in self.cameras]

    @property
    def duration(self) -> float:
        return self.times[-1]

    def _hermite(self, values: np.ndarray, i: int, u: float, h: float):
        def tangent(j):
            a, b = max(j - 1, 0), min(j + 1, len(self.times) - 1)
            dt = self.times[b] - self.times[a]
            return (values[b] - values[a]) / dt if dt > 0 else values[j] * 0
        m0, m1 = tangent(i) * h, tangent(i + 1) * h
        u2, u3 = u * u, u * u * u
        return ((2 * u3 - 3 * u2 + 1) * values[i] + (u3 - 2 * u2 + u) * m0 +
                (-2 * u3 + 3 * u2) * values[i + 1] + (u3 - u2) * m1)

    def at(self, t: float) -> dict:
        if t <= self.times[0] or len(self.times) == 1:
            return dict(self.cameras[0])
        if t >= self.times[-1]:
            return dict(self.cameras[-1])
        i = bisect_right(self.times, t) - 1
        h = self.times[i + 1] - self.times[i]
        u = (t - self.times[i]) / h
        eye = self._hermite(self._eyes, i, u, h)
        dist = max(float(self._hermite(self._dist, i, u, h)), 1e-6)
        m = _matrix(_slerp(self._q[i], self._q[i + 1], u))
        a, b = self.cameras[i], self.cameras[i + 1]
        mix = lambda k: a[k] + u * (b[k] - a[k])  # noqa: E731
        return make(eye, eye - m[:, 2] * dist, m[:, 1], mix("fov"), mix("ortho_height"), mix("near"))


def keyframes_from_json(doc: dict, box) -> list[dict]:
    """A flight-path document as flightpaths/*.json and the core's parse_flight_path have them:
    "world" keyframes carry eye, center and up; "volume" keyframes carry center in box units,
    eye_dir and distance in half diagonals."""
    if not isinstance(doc, dict) or not isinstance(doc.get("keyframes"), list) or not doc["keyframes"]:
        raise invalid("flight path needs a non-empty \"keyframes\" list")
    space = doc.get("space", "world")
    if space not in ("world", "volume"):
        raise invalid(f"flight path space must be \"world\" or \"volume\", not \"{space}\"")
    fov = float(doc.get("fov", 30))
    if space == "volume":
        lo, hi = box
        centre, half, half_diagonal = (lo + hi) / 2, (hi - lo) / 2, 0.5 * np.linalg.norm(hi - lo)
    out = []
    for n, k in enumerate(doc["keyframes"]):
        if not isinstance(k, dict):
            raise invalid(f"keyframe {n}: not an object")
        try:
            t = float(k.get("t", n / 30))
            if space == "world":
                cam = {**k["camera"]} if "camera" in k else {"eye": k["eye"], "center": k["center"], "up": k["up"]}
                cam.setdefault("fov", k.get("fov", fov))
            else:
                c = centre + np.array(k["center"], float) * half
                d = np.array(k["eye_dir"], float)
                eye = c + d / np.linalg.norm(d) * float(k["distance"]) * half_diagonal
                cam = make(eye, c, k["up"], k.get("fov", fov))
        except (KeyError, TypeError, ValueError) as e:
            raise invalid(f"keyframe {n}: needs t and a camera ({e})")
        try:
            out.append({"t": t, "camera": validate(cam)})
        except Exception as e:
            raise invalid(f"keyframe {n}: {getattr(e, 'message', e)}")
    return out


def builtin_paths(folder: Path) -> dict[str, dict]:
    """The thesis' suites under flightpaths/ (axisorbit, typicalview), as parsed JSON."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}


# ---------------------------------------------------------------------------------------------
# Joystick flying

def fly(c: dict, stick: dict, dt: float, default_speed: float) -> dict:
    """The camera after `dt` seconds of a 6-degree-of-freedom stick (axes in [-1, 1]) in the
    camera's own frame: yaw, pitch and roll at up to 90 degrees a second, translation at
    `speed` world units a second (the centre moves with the eye)."""
    turn = math.radians(90) * dt
    q = _quaternion(_frame(c))
    m = _matrix(q)
    right, up, forward = m[:, 0], m[:, 1], -m[:, 2]
    for axis, amount in ((up, -stick.get("yaw", 0)), (right, stick.get("pitch", 0)),
                         (forward, stick.get("roll", 0))):
        if amount:
            q = _mul(_rotate(axis, amount * turn), q)
    speed = stick.get("speed") or default_speed
    move = (right * stick.get("strafe_x", 0) + up * stick.get("strafe_y", 0) +
            forward * stick.get("forward", 0)) * speed * dt
    m = _matrix(q / np.linalg.norm(q))
    dist = float(np.linalg.norm(np.subtract(c["center"], c["eye"])))
    eye = np.array(c["eye"]) + move
    return make(eye, eye - m[:, 2] * dist, m[:, 1], c["fov"], c.get("ortho_height", 0), c.get("near", 0))
