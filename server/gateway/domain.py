"""The gateway's own types for what it renders, whichever door a request comes through (REST,
the WebSocket, an offline job): cameras, keyframes, clip planes and boxes, transfer functions and
frames.

Coordinates are world units, as in the core and the CLI: voxel (i, j, k) sits at
(i*sx, j*sy, k*sz). These types say what a thing is; the core's rules about which values make
sense (cameras.validate, transfer_functions.validate_json) are applied where a value comes in.
"""
from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from .protocol import render

Vec3 = tuple[float, float, float]


class Camera(BaseModel):
    """A camera as the core has it (server/core/camera.h): the CLI's --eye/--center/--up/--fov."""
    model_config = ConfigDict(frozen=True)

    eye: Vec3
    center: Vec3
    up: Vec3
    fov: float = Field(30.0, description="vertical field of view, degrees")
    ortho_height: float = Field(0.0, description="above 0: orthographic, this tall in world units")
    near: float = Field(0.0, description="the near plane's distance from the eye")


class Keyframe(BaseModel):
    """A world-space keyframe: the camera `t` seconds from the start of a flight path."""
    model_config = ConfigDict(frozen=True)

    t: float
    camera: Camera


class Clip(BaseModel):
    """A clip plane: the world points p with dot(normal, p) <= offset are kept."""
    model_config = ConfigDict(frozen=True)

    normal: Vec3
    offset: float = 0.0


class ClipBox(BaseModel):
    """A clip box: the world points p with min <= p <= max on every axis are kept."""
    model_config = ConfigDict(frozen=True)

    min: Vec3
    max: Vec3


@dataclass
class TransferFunction:
    """A transfer function with a name: `id` and `version` identify `body` everywhere."""
    id: str
    version: int
    body: render.TransferFunction


@dataclass
class Frame:
    image: bytes
    format: int
    width: int
    height: int
    stats: render.FrameStats
    render_ms: float  # request sent to result received
