"""The limits and defaults the gateway shares with the core, asked once at start-up of
`rendasunder-render --print-defaults` (as the presets are of --print-presets), so that the
gateway never holds a copy of a number that lives in C++."""
from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Orbit:
    """The core's first view: azimuth about +Y from +Z, elevation towards +Y (degrees), distance
    in half diagonals of the volume."""
    azimuth: float
    elevation: float
    distance: float


@dataclass(frozen=True)
class CoreDefaults:
    step: tuple[float, float]   # the sampling step's range, in voxels
    transfer_function_points: int  # the most points a transfer function may have per curve
    width: int
    height: int
    default_step: float  # voxels: what a frame without a step of its own samples at
    orbit: Orbit
    ray_share: tuple[float, ...]  # of a full frame's rays, cast at each resolution level
    accumulate: int = 64  # the most jittered frames a still frame may average

    @classmethod
    def parse(cls, doc: dict) -> "CoreDefaults":
        limits, defaults = doc["limits"], doc["defaults"]
        o = defaults["orbit"]
        return cls(step=(float(limits["step"][0]), float(limits["step"][1])),
                   transfer_function_points=int(limits["transfer_function_points"]),
                   width=int(defaults["width"]), height=int(defaults["height"]),
                   default_step=float(defaults["step"]),
                   orbit=Orbit(float(o["azimuth"]), float(o["elevation"]), float(o["distance"])),
                   ray_share=tuple(float(s) for s in doc["ray_share"]),
                   accumulate=int(limits["accumulate"]))

    @classmethod
    def ask(cls, render_binary: Path) -> "CoreDefaults":
        out = subprocess.run([str(render_binary), "--print-defaults"], capture_output=True,
                             text=True, check=True, timeout=30).stdout
        return cls.parse(json.loads(out))
