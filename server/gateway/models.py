"""The bodies of the REST requests. Each field says what it is; the core's rules about values
(a valid camera, transfer function, size, step) are applied by the code that uses them, with the
same messages for every door."""
from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, StrictFloat, StrictInt

from .domain import Camera, Clip, ClipBox, Vec3

TransferFunctionField = str | dict[str, Any] | None  # a preset name or the CLI's JSON form


class SnapshotBody(BaseModel):
    camera: Camera
    tf: TransferFunctionField = Field(None, description="a preset name or the CLI's JSON form")
    width: int | None = Field(None, description="the core's default width when absent")
    height: int | None = Field(None, description="the core's default height when absent")
    format: Literal["png", "jpeg"] = "png"
    quality: int = 90
    step: float | None = None
    shading: bool = False
    mode: Literal["composite", "mip"] = "composite"
    clip: Clip | None = None
    clip_box: ClipBox | None = Field(None, description="keeps the world points inside; with clip, both cut")
    accumulate: int = Field(1, description="the mean of this many jittered frames: no sampling grain")
    filter: Literal["linear", "tricubic"] = Field(
        "linear", description="trilinear, or the tricubic B-spline: smooth surfaces, 8x the reads")


class KeyframeDoc(BaseModel):
    """One keyframe of a flight-path document. World space: `camera` (or eye, center and up beside
    t). Volume space: center in box units, eye_dir, distance in half diagonals, and up."""
    t: float | None = Field(None, description="seconds from the start; n/30 for keyframe n when absent")
    camera: Camera | None = None
    eye: Vec3 | None = None
    center: Vec3 | None = None
    up: Vec3 | None = None
    eye_dir: Vec3 | None = None
    distance: float | None = None
    fov: float | None = Field(None, description="the document's fov when absent")


MAX_KEYFRAMES = 10_000  # in one flight path


class FlightPathDoc(BaseModel):
    """A flight path as flightpaths/*.json and the core's parse_flight_path have it."""
    space: Literal["world", "volume"] = "world"
    fov: float = 30
    keyframes: list[KeyframeDoc] = Field(max_length=MAX_KEYFRAMES)


class FlightPathBody(FlightPathDoc):
    name: str
    dataset: str | None = Field(None, description="needed to place volume-space keyframes")


class RenameBody(BaseModel):
    name: str


class JobSettings(BaseModel):
    step: StrictFloat | None = None
    shading: bool = False
    mode: Literal["composite", "mip"] = "composite"
    clip: Clip | None = None
    clip_box: ClipBox | None = None
    filter: Literal["linear", "tricubic"] = "linear"


class JobBody(BaseModel):
    path: str = Field(description="a flight path id")
    dataset: str | None = Field(None, description="the default dataset when absent")
    width: StrictInt | None = Field(None, description="the core's default width when absent")
    height: StrictInt | None = Field(None, description="the core's default height when absent")
    fps: StrictFloat = 30
    tf: TransferFunctionField = Field(None, description="the dataset's default preset when absent")
    settings: JobSettings = JobSettings()


class IngestionBody(BaseModel):
    name: str = Field(description="the new dataset's id")
    inputs: list[str] = Field(min_length=1, max_length=100_000,
                              description="paths relative to the data directory")
    bits: Literal[8, 16] | None = Field(None, description="8 unless a label map's ids need 16")
    window: list[float] | None = Field(None, min_length=2, max_length=2, description="[lo, hi]")
    labels: bool = Field(False, description="a label map: ids copied unchanged, no window")
    dims: list[int] | None = Field(None, min_length=3, max_length=3, description="raw input")
    dtype: Literal["uint8", "int8", "uint16", "int16", "uint32", "int32", "float32",
                   "float64"] | None = None
    endian: Literal["little", "big"] = "little"
    spacing: list[float] | None = Field(None, min_length=3, max_length=3)
    header_bytes: int = Field(0, ge=0)
