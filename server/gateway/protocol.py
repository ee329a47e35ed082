"""The generated protobuf modules (render.proto, session.proto), from the build tree.

The build writes them to <build>/python (proto/CMakeLists.txt); nothing generated is committed.
"""
from __future__ import annotations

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

__all__ = ["render", "session"]
