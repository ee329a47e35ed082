"""The generated protobuf modules (render.proto, session.proto), from the build tree.

The build writes them to <build>/python (proto/CMakeLists.txt); nothing generated is committed.
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

_build = Path(os.environ.get("RENDASUNDER_BUILD", Path(__file__).resolve().parents[2] / "build"))
_python = str(_build.resolve() / "python")
if _python not in sys.path:
    sys.path.insert(0, _python)

try:
    from rendasunder.v1 import render_pb2 as render  # noqa: E402
    from rendasunder.v1 import session_pb2 as session  # noqa: E402
except ImportError as e:  # pragma: no cover - a build step missing
    raise ImportError(f"generated protobuf code not found in {_python}: run `make build` ({e})")

__all__ = ["render", "session", "FLOAT_MAX", "finite_float"]

FLOAT_MAX = 3.4028234663852886e38  # the largest finite value of a protobuf `float` (32 bits)


def finite_float(x: int | float) -> bool:
    """Whether a number stays finite in a protobuf `float` field. What JSON brings is a 64-bit
    float or an integer of any length; beyond FLOAT_MAX it would reach the cluster as infinity,
    which the cluster refuses (today without an answer: the request waits out its timeout)."""
    try:
        return math.isfinite(x) and abs(x) <= FLOAT_MAX
    except OverflowError:  # an integer beyond any float
        return False
