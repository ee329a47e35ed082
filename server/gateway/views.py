"""Views: what a link to a view carries (the browser's URL state, client-web/src/urlstate.ts), and
the short ids that stand for the long ones (a curve of many points) in the store.

A view is validated in full before it is kept: known keys only, finite numbers, the core's rules
for a camera, the curves (opacity and gradient opacity), a clip plane and a clip box. Its id is a
digest of its canonical JSON, so the same view saved twice is one row and one id; the store keeps
the MAX_VIEWS used last (store.py).
"""
from __future__ import annotations

import base64
import hashlib
import json
import re
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from . import cameras
from .datasets import check_id
from .errors import ApiError, invalid
from .protocol import finite_float, render
from .store import Store

# A request body: the opacity and gradient-opacity curves of the core's 4096 points each, with the
# digits the client keeps (urlstate.ts), are ~170 KB.
MAX_VIEW_BYTES = 256 << 10
MAX_POINTS = 4096           # the core's limit of points per curve (CoreDefaults)
MAX_LABELS, MAX_LABEL_ID = 4096, 65535  # the core's label maps (kMaxLabelId)
ID = re.compile(r"[A-Za-z0-9_-]{16}")  # 12 bytes of SHA-256, base64url


def _finite(x: float) -> float:
    if not finite_float(x):
        raise ValueError("must be a finite number (within a 32-bit float)")
    return x


Number = Annotated[float, Field(allow_inf_nan=False), AfterValidator(_finite)]
Vec3 = tuple[Number, Number, Number]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class ViewCamera(Strict):
    eye: Vec3
    center: Vec3
    up: Vec3
    fov: Number = 30.0


class ViewTf(Strict):
    """The transfer-function editor's state: a preset's colour map placed by window and level,
    the opacity curve, [[value, alpha], ...] by increasing value, and the gradient-opacity curve,
    [[magnitude, factor], ...] by increasing magnitude (none: gradient opacity off)."""
    preset: str = Field(max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    window: Number = Field(1.0, gt=0, le=1)
    level: Number = Field(0.5, ge=0, le=1)
    opacity: list[tuple[Number, Number]] = Field(min_length=1, max_length=MAX_POINTS)
    gradient_opacity: list[tuple[Number, Number]] | None = Field(None, min_length=1, max_length=MAX_POINTS)


class ViewClip(Strict):
    """The clip plane: its normal, and its depth from the volume's centre in half diagonals."""
    normal: Vec3
    depth: Number = Field(0.0, ge=-1, le=1)


class ViewClipBox(Strict):
    """The clip box: what is kept, in world units."""
    min: Vec3
    max: Vec3


class View(Strict):
    v: Literal[1] = 1  # the format's version
    dataset: str = Field(max_length=128)
    camera: ViewCamera
    tf: ViewTf | None = None
    shading: bool = False
    mode: Literal["composite", "mip"] = "composite"
    clip: ViewClip | None = None
    clip_box: ViewClipBox | None = None
    layout: str | None = Field(None, max_length=32, pattern=r"^[A-Za-z0-9_.+-]+$")
    # A label map as edited, by decimal id: [r, g, b, a] (panel-labels.ts).
    labels: dict[Annotated[str, Field(pattern=r"^[0-9]{1,5}$")],
                 tuple[Number, Number, Number, Number]] | None = Field(None, max_length=MAX_LABELS)


def _check_curve(points: list[tuple[float, float]], where: str, x: str, y: str) -> None:
    """A curve's y within [0, 1] and its x in order."""
    if not all(0 <= b <= 1 for _, b in points):
        raise invalid(f"{where}: {y}s must be within [0, 1]")
    if any(q[0] < p[0] for p, q in zip(points, points[1:])):
        raise invalid(f"{where}: {x}s must not decrease")


def check(view: View) -> View:
    """The rules a schema cannot say: a camera the core takes, curves in order, a plane with a
    normal, a box with min <= max."""
    check_id(view.dataset, "dataset")
    c = view.camera
    cameras.validate(cameras.make(c.eye, c.center, c.up, c.fov))
    if view.tf is not None:
        _check_curve(view.tf.opacity, "tf.opacity", "value", "alpha")
        gradient = view.tf.gradient_opacity
        if gradient is not None:
            if any(m < 0 for m, _ in gradient):
                raise invalid("tf.gradient_opacity: magnitudes must not be negative")
            _check_curve(gradient, "tf.gradient_opacity", "magnitude", "factor")
    if view.clip is not None and not any(view.clip.normal):
        raise invalid("clip.normal must not be zero (leave clip out for no clip plane)")
    if view.clip_box is not None and not all(a <= b for a, b in zip(view.clip_box.min, view.clip_box.max)):
        raise invalid("clip_box: min must not exceed max on any axis")
    for key, rgba in (view.labels or {}).items():
        if int(key) > MAX_LABEL_ID or str(int(key)) != key:
            raise invalid(f"labels: '{key}' is not a label id (0..{MAX_LABEL_ID}, no leading zeros)")
        if not all(0 <= x <= 1 for x in rgba):
            raise invalid(f"labels.{key}: colour and opacity must be within [0, 1]")
    return view


def parse(body: bytes) -> View:
    """A view from a request body, or an ApiError naming what is wrong."""
    if len(body) > MAX_VIEW_BYTES:
        raise ApiError(render.ERROR_CODE_TOO_LARGE,
                       f"a view of {len(body)} bytes exceeds the limit of {MAX_VIEW_BYTES}")
    try:
        view = View.model_validate_json(body)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise invalid(f"{where}: {first['msg']}" if where else first["msg"])
    return check(view)


def canonical(view: View) -> str:
    return json.dumps(view.model_dump(exclude_none=True), separators=(",", ":"), sort_keys=True)


def view_id(doc: str) -> str:
    return base64.urlsafe_b64encode(hashlib.sha256(doc.encode()).digest()[:12]).decode()


def check_view_id(vid: str) -> str:
    if not ID.fullmatch(vid):
        raise invalid(f"'{vid[:64]}' is not a valid view id (16 characters of A-Z a-z 0-9 _ -)")
    return vid


class Views:
    def __init__(self, store: Store):
        self.store = store

    def save(self, body: bytes) -> str:
        doc = canonical(parse(body))
        vid = view_id(doc)
        self.store.put_view(vid, doc)
        return vid

    def get(self, vid: str) -> dict:
        return json.loads(self.store.get_view(check_view_id(vid)))
