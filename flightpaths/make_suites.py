"""Writes the thesis' test suites as flight paths: axisorbit (§4.3) and typicalview (§6.3).

Run from anywhere: python3 flightpaths/make_suites.py. The JSON files beside this script are its
output and are committed, so the renderer and the browser can replay them.

Flight paths in "volume" space place the camera relative to the volume: `center` in box units
((-1,-1,-1) and (1,1,1) are opposite corners of the volume), the eye at `center + eye_dir *
distance` with distance in half diagonals, `up` a world direction, `fov` the vertical field of view.
"""

import json
import math
from pathlib import Path

FPS = 30
FOV = 30.0
DISTANCE = 3.5  # half diagonals: the whole volume fits in a 30 degree view with a margin


def rot(axis, degrees):
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def apply_transposed(m, v):
    return [sum(m[k][i] * v[k] for k in range(3)) for i in range(3)]


def clean(v):
    return [round(x, 9) + 0.0 for x in v]


def keyframe(frame, center, eye_dir, distance, up):
    return {
        "t": round((frame - 1) / FPS, 6),
        "center": clean(center),
        "eye_dir": clean(eye_dir),
        "distance": round(distance, 6),
        "up": clean(up),
    }


def axisorbit():
    """132 views: the volume turns 180 degrees about Y, X, Z, then about X after 45 about Y.

    Turning the volume by R is the camera turning by R's inverse, seen from +Z with +Y up.
    """
    frames = []
    for f in range(1, 133):
        segment, i = divmod(f - 1, 33)
        angle = 180.0 * i / 32
        if segment == 0:
            r = rot("y", angle)
        elif segment == 1:
            r = rot("x", angle)
        elif segment == 2:
            r = rot("z", angle)
        else:
            r = matmul(rot("x", angle), rot("y", 45.0))
        eye_dir = apply_transposed(r, [0, 0, 1])
        up = apply_transposed(r, [0, 1, 0])
        frames.append(keyframe(f, [0, 0, 0], eye_dir, DISTANCE, up))
    return frames


def typicalview():
    """150 views: from the whole volume, zoom in and up to its top quarter by frame 75 while
    circling it, then back out and down to the start by frame 150."""
    frames = []
    for f in range(1, 151):
        phase = (f - 1) / 149
        u = 0.5 - 0.5 * math.cos(2 * math.pi * phase)  # 0 -> 1 -> 0
        azimuth = math.radians(360.0 * phase)
        elevation = math.radians(25.0 * u)
        eye_dir = [
            math.sin(azimuth) * math.cos(elevation),
            math.sin(elevation),
            math.cos(azimuth) * math.cos(elevation),
        ]
        up = [
            -math.sin(azimuth) * math.sin(elevation),
            math.cos(elevation),
            -math.cos(azimuth) * math.sin(elevation),
        ]
        frames.append(keyframe(f, [0, 0.75 * u, 0], eye_dir, DISTANCE - 2.3 * u, up))
    return frames


def main():
    here = Path(__file__).resolve().parent
    suites = {
        "axisorbit": ("Thesis §4.3: 180 degree turns about Y, X, Z, then X after 45 about Y.",
                      axisorbit()),
        "typicalview": ("Thesis §6.3: zoom in and up to the top quarter while circling, and back.",
                        typicalview()),
    }
    for name, (description, frames) in suites.items():
        head = {"name": name, "description": description, "space": "volume", "fov": FOV}
        lines = ",\n".join("  " + json.dumps(k, ensure_ascii=False) for k in frames)
        text = json.dumps(head, ensure_ascii=False)[:-1] + ', "keyframes": [\n' + lines + "\n]}\n"
        (here / f"{name}.json").write_text(text)


if __name__ == "__main__":
    main()
