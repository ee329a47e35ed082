"""Cameras as the core has them (server/core/camera.h), in numpy: validation, the orbit camera,
flight-path interpolation, and flying with a joystick. A camera is a domain.Camera in world
units, exactly the CLI's conventions.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from .domain import Camera, Keyframe
from .errors import invalid
from .protocol import finite_float, render, session as spb


def make(eye, center, up, fov=30.0, ortho_height=0.0, near=0.0) -> Camera:
    return Camera(eye=tuple(float(x) for x in eye), center=tuple(float(x) for x in center),
                  up=tuple(float(x) for x in up), fov=float(fov),
                  ortho_height=float(ortho_height), near=float(near))


def validate(c: Camera) -> Camera:
    """The core's validate(Camera): the camera itself, or an ApiError naming the problem."""
    eye, center, up = np.array(c.eye), np.array(c.center), np.array(c.up)
    fov, ortho, near = c.fov, c.ortho_height, c.near
    if not all(finite_float(v) for v in (*c.eye, *c.center, *c.up)):
        raise invalid("camera eye, center and up must be finite numbers (got NaN or infinity, "
                      "or beyond the 32-bit floats the cluster takes)")
    if not all(finite_float(v) for v in (fov, ortho, near)):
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
    return c


def to_proto(c: Camera) -> render.Camera:
    p = render.Camera(fov_deg=c.fov, ortho_height=c.ortho_height, near=c.near)
    for name in ("eye", "center", "up"):
        v = getattr(p, name)
        v.x, v.y, v.z = getattr(c, name)
    return p


def from_proto(p: render.Camera) -> Camera:
    v = lambda q: [q.x, q.y, q.z]  # noqa: E731
    return make(v(p.eye), v(p.center), v(p.up), p.fov_deg, p.ortho_height, p.near)


def orbit(box, azimuth_deg: float, elevation_deg: float, distance: float, fov: float = 30.0) -> Camera:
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

def _frame(c: Camera) -> np.ndarray:
    forward = np.subtract(c.center, c.eye)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, c.up)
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
    """Keyframes sorted by time, and the camera at any time: positions on a cubic Hermite spline
    through the keyframes with tangents from their neighbours (smooth, through every keyframe at
    its time), orientation by slerp."""

    def __init__(self, keyframes: list[Keyframe]):
        if not keyframes:
            raise invalid("a flight path needs at least one keyframe")
        self.times = [k.t for k in keyframes]
        if any(not math.isfinite(t) or t < 0 for t in self.times):
            raise invalid("keyframe times must be finite and not negative")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise invalid("keyframe times must increase")
        self.cameras = [validate(k.camera) for k in keyframes]
        self._eyes = np.array([c.eye for c in self.cameras])
        self._dist = np.array([np.linalg.norm(np.subtract(c.center, c.eye)) for c in self.cameras])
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

    def at(self, t: float) -> Camera:
        if t <= self.times[0] or len(self.times) == 1:
            return self.cameras[0]
        if t >= self.times[-1]:
            return self.cameras[-1]
        i = bisect_right(self.times, t) - 1
        h = self.times[i + 1] - self.times[i]
        u = (t - self.times[i]) / h
        eye = self._hermite(self._eyes, i, u, h)
        dist = max(float(self._hermite(self._dist, i, u, h)), 1e-6)
        m = _matrix(_slerp(self._q[i], self._q[i + 1], u))
        a, b = self.cameras[i], self.cameras[i + 1]
        mix = lambda k: getattr(a, k) + u * (getattr(b, k) - getattr(a, k))  # noqa: E731
        return make(eye, eye - m[:, 2] * dist, m[:, 1], mix("fov"), mix("ortho_height"), mix("near"))


# ---------------------------------------------------------------------------------------------
# Joystick flying

@dataclass(frozen=True)
class Stick:
    """A 6-degree-of-freedom stick in the camera's own frame, axes in [-1, 1]; `speed` in world
    units a second, 0 for the flier's default."""
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    strafe_x: float = 0.0
    strafe_y: float = 0.0
    forward: float = 0.0
    speed: float = 0.0

    @classmethod
    def from_proto(cls, j: spb.Joystick) -> "Stick":
        axes = [j.yaw, j.pitch, j.roll, j.strafe_x, j.strafe_y, j.forward]
        if not all(math.isfinite(v) for v in [*axes, j.speed]):
            raise invalid("joystick axes must be finite numbers")
        return cls(*(max(-1.0, min(1.0, v)) for v in axes), speed=max(j.speed, 0.0))

    @property
    def idle(self) -> bool:
        return not any((self.yaw, self.pitch, self.roll, self.strafe_x, self.strafe_y, self.forward))


def fly(c: Camera, stick: Stick, dt: float, default_speed: float) -> Camera:
    """The camera after `dt` seconds of the stick: yaw, pitch and roll at up to 90 degrees a
    second, translation at the stick's speed (the centre moves with the eye)."""
    turn = math.radians(90) * dt
    q = _quaternion(_frame(c))
    m = _matrix(q)
    right, up, forward = m[:, 0], m[:, 1], -m[:, 2]
    for axis, amount in ((up, -stick.yaw), (right, stick.pitch), (forward, stick.roll)):
        if amount:
            q = _mul(_rotate(axis, amount * turn), q)
    speed = stick.speed or default_speed
    move = (right * stick.strafe_x + up * stick.strafe_y + forward * stick.forward) * speed * dt
    m = _matrix(q / np.linalg.norm(q))
    dist = float(np.linalg.norm(np.subtract(c.center, c.eye)))
    eye = np.array(c.eye) + move
    return make(eye, eye - m[:, 2] * dist, m[:, 1], c.fov, c.ortho_height, c.near)
