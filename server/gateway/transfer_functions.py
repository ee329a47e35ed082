"""Transfer functions: the core's presets (asked of `rendasunder-render --print-presets`, so
there is one definition of each), the CLI's JSON form, and conversion to protobuf.

JSON form, as the CLI reads it: {"opacity": [[value, alpha], ...], "color": [[value, r, g, b], ...],
"unit_distance": D, "gradient_opacity": [[magnitude, factor], ...]}, the last two optional:
gradient opacity multiplies each sample's opacity by a factor of its gradient's magnitude (value per
world unit of length).

A label map's: {"labels": {"ID": [r, g, b, a], ...}, "unit_distance": D}, one colour and opacity per
label id (decimal, 0..65535), ids not listed transparent; "opacity" and "color" are then absent or
empty, and gradient opacity does not apply (the core's TransferFunction::labels).
"""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
from pathlib import Path

from .domain import TransferFunction
from .errors import ApiError, invalid
from .protocol import finite_float, render

MAX_LABEL_ID = 65535
_LABEL_ID = re.compile(r"[0-9]{1,5}")  # decimal digits only: no sign, space, point or 0x


def validate_json(doc, max_points: int) -> dict:
    """The core's validate(TransferFunction) on the JSON form, with the core's limit of points
    per curve (CoreDefaults.transfer_function_points); raises an ApiError."""
    if not isinstance(doc, dict):
        raise invalid("transfer function must be a JSON object with \"opacity\" and \"color\"")
    def rows(key, n, what, optional=False):
        value = doc.get(key, [] if optional else None)
        if not isinstance(value, list) or not (value or optional):
            raise invalid(f"transfer function needs \"{key}\": [{what}, ...]")
        if len(value) > max_points:
            raise invalid(f"transfer function has more than {max_points} {key} points")
        out = []
        for row in value:
            if (not isinstance(row, list) or len(row) != n or
                    not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in row)):
                raise invalid(f"{key} points must be [{what}]")
            if not all(finite_float(x) for x in row):
                raise invalid(f"transfer function {key} must be finite numbers")
            if not all(0 <= x <= 1 for x in row[1:]):
                raise invalid(f"transfer function {key} components must be within [0, 1]")
            out.append([float(x) for x in row])
        if any(b[0] < a[0] for a, b in zip(out, out[1:])):
            raise invalid(f"transfer function {key} points must be sorted by {what.split(',')[0]}")
        return out
    if "labels" in doc:
        result = {"labels": _labels(doc, max_points)}
        return _with_unit_distance(doc, result)
    result = {"opacity": rows("opacity", 2, "value, alpha"), "color": rows("color", 4, "value, r, g, b")}
    gradient = rows("gradient_opacity", 2, "magnitude, factor", optional=True)
    if any(m < 0 for m, _ in gradient):
        raise invalid("gradient_opacity magnitudes must not be negative")
    if gradient:
        result["gradient_opacity"] = gradient
    return _with_unit_distance(doc, result)


def _with_unit_distance(doc: dict, result: dict) -> dict:
    unit = doc.get("unit_distance", 0)
    if not isinstance(unit, (int, float)) or isinstance(unit, bool) or not finite_float(unit):
        raise invalid("unit_distance must be a finite number")
    if unit > 0:
        result["unit_distance"] = float(unit)
    return result


def _labels(doc: dict, max_points: int) -> dict[str, list[float]]:
    """A label map's colours by id, keyed by the id's canonical decimal form, in id order."""
    for key in ("opacity", "color"):
        if doc.get(key, []) != []:
            raise invalid(f"a label map's transfer function takes no \"{key}\" (its \"labels\" "
                          "give each label's colour and opacity)")
    if doc.get("gradient_opacity", []) != []:
        raise invalid("gradient_opacity does not apply to a label map")
    labels = doc["labels"]
    if not isinstance(labels, dict) or not labels:
        raise invalid("transfer function \"labels\" must be an object of at least one label id: "
                      "[r, g, b, a]")
    if len(labels) > max_points:
        raise invalid(f"transfer function has more than {max_points} labels")
    out: dict[int, list[float]] = {}
    for key, rgba in labels.items():
        if not (isinstance(key, str) and _LABEL_ID.fullmatch(key) and int(key) <= MAX_LABEL_ID):
            raise invalid(f"label ids must be decimal integers 0..{MAX_LABEL_ID}, not "
                          f"'{str(key)[:16]}'")
        if int(key) in out:
            raise invalid(f"label {int(key)} is given twice")
        if (not isinstance(rgba, list) or len(rgba) != 4 or
                not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in rgba)):
            raise invalid(f"label {int(key)}: a label's colour must be [r, g, b, a]")
        if not all(finite_float(x) and 0 <= x <= 1 for x in rgba):
            raise invalid(f"label {int(key)}: r, g, b and a must be finite numbers within [0, 1]")
        out[int(key)] = [float(x) for x in rgba]
    return {str(i): out[i] for i in sorted(out)}


def to_proto(doc: dict) -> render.TransferFunction:
    p = render.TransferFunction(unit_distance=doc.get("unit_distance", 0))
    for v, a in doc.get("opacity", []):
        p.opacity.add(value=v, alpha=a)
    for v, r, g, b in doc.get("color", []):
        p.color.add(value=v, r=r, g=g, b=b)
    for m, f in doc.get("gradient_opacity", []):
        p.gradient_opacity.add(magnitude=m, factor=f)
    for key, (r, g, b, a) in doc.get("labels", {}).items():
        p.labels.add(id=int(key), r=r, g=g, b=b, a=a)
    return p


def from_proto(p: render.TransferFunction) -> dict:
    if p.labels:
        doc = {"labels": {str(c.id): [c.r, c.g, c.b, c.a] for c in p.labels}}
        if len(doc["labels"]) < len(p.labels):  # a dict would keep one of them silently
            ids = sorted(c.id for c in p.labels)
            raise invalid(f"label {next(a for a, b in zip(ids, ids[1:]) if a == b)} is given twice")
        if p.opacity or p.color:  # kept, so that validate_json refuses them
            doc.update(opacity=[[o.value, o.alpha] for o in p.opacity],
                       color=[[c.value, c.r, c.g, c.b] for c in p.color])
    else:
        doc = {"opacity": [[o.value, o.alpha] for o in p.opacity],
               "color": [[c.value, c.r, c.g, c.b] for c in p.color]}
    if p.unit_distance > 0:
        doc["unit_distance"] = p.unit_distance
    if p.gradient_opacity:
        doc["gradient_opacity"] = [[g.magnitude, g.factor] for g in p.gradient_opacity]
    return doc


def named(doc: dict) -> TransferFunction:
    """A transfer function named by its content: the same points are never sent twice."""
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]
    return TransferFunction(f"h-{digest}", 1, to_proto(doc))


class Presets:
    """The core's presets for 8- and 16-bit data."""

    def __init__(self, render_binary: Path):
        self._by_bits = {}
        for bits in (8, 16):
            out = subprocess.run([str(render_binary), "--print-presets", str(bits)],
                                 capture_output=True, text=True, check=True, timeout=30).stdout
            self._by_bits[bits] = json.loads(out)
        self.names = list(self._by_bits[8])

    def get(self, name: str, bits: int) -> dict:
        try:
            return self._by_bits[bits][name]
        except KeyError:
            raise ApiError(render.ERROR_CODE_NOT_FOUND,
                           f"unknown transfer function preset '{name[:64]}' ({', '.join(self.names)})")

    def all(self, bits: int) -> dict[str, dict]:
        return dict(self._by_bits[bits])
