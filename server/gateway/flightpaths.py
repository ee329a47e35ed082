"""Flight paths as the REST routes, the sessions and the offline jobs see them: saved ones from
the store (world space) and the thesis' suites, built in and read-only (volume space, placed
around whichever dataset they are played on)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import cameras
from .datasets import Dataset, check_id
from .domain import Camera, Keyframe
from .errors import ApiError, invalid
from .models import FlightPathBody, FlightPathDoc
from .store import Store, conflict


def world_keyframes(doc: FlightPathDoc, box) -> list[Keyframe]:
    """A flight-path document's keyframes in world space, validated; volume-space keyframes are
    placed in `box`, the volume's (lo, hi)."""
    if not doc.keyframes:
        raise invalid("flight path needs a non-empty \"keyframes\" list")
    if doc.space == "volume":
        lo, hi = box
        centre, half, half_diagonal = (lo + hi) / 2, (hi - lo) / 2, 0.5 * np.linalg.norm(hi - lo)
    out = []
    for n, k in enumerate(doc.keyframes):
        fov = doc.fov if k.fov is None else k.fov
        if doc.space == "volume":
            if k.center is None or k.eye_dir is None or k.distance is None or k.up is None:
                raise invalid(f"keyframe {n}: needs center, eye_dir, distance and up")
            c = centre + np.array(k.center) * half
            d = np.array(k.eye_dir)
            camera = cameras.make(c + d / np.linalg.norm(d) * k.distance * half_diagonal, c, k.up, fov)
        elif k.camera is not None:
            camera = k.camera if "fov" in k.camera.model_fields_set else k.camera.model_copy(update={"fov": fov})
        elif k.eye is not None and k.center is not None and k.up is not None:
            camera = Camera(eye=k.eye, center=k.center, up=k.up, fov=fov)
        else:
            raise invalid(f"keyframe {n}: needs t and a camera")
        try:
            out.append(Keyframe(t=n / 30 if k.t is None else k.t, camera=cameras.validate(camera)))
        except ApiError as e:
            raise invalid(f"keyframe {n}: {e.message}")
    return out


class FlightPaths:
    def __init__(self, store: Store, builtin_dir: Path):
        self.store = store
        # The thesis' suites under flightpaths/ (axisorbit, typicalview): as written, and parsed.
        self.builtin = {p.stem: json.loads(p.read_text()) for p in sorted(builtin_dir.glob("*.json"))}
        self._builtin_docs = {pid: FlightPathDoc.model_validate(doc) for pid, doc in self.builtin.items()}

    def builtin_summary(self, pid: str) -> dict:
        doc = self.builtin[pid]
        frames = doc["keyframes"]
        return {"id": pid, "name": doc.get("name", pid), "description": doc.get("description", ""),
                "dataset": None, "builtin": True, "space": doc.get("space", "world"),
                "frames": len(frames), "duration": float(frames[-1].get("t", (len(frames) - 1) / 30))}

    def resolve(self, pid: str, ds: Dataset) -> list[Keyframe]:
        """World-space keyframes of a path for a dataset."""
        check_id(pid, "flight path")
        if pid in self.builtin:
            return world_keyframes(self._builtin_docs[pid], ds.box())
        return [Keyframe.model_validate(k) for k in self.store.get_path(pid)["keyframes"]]

    def get(self, pid: str, ds: Dataset | None) -> dict:
        check_id(pid, "flight path")
        if pid in self.builtin:
            out = self.builtin_summary(pid)
            if ds is not None:
                out.update(keyframes=[k.model_dump() for k in self.resolve(pid, ds)], space="world",
                           dataset=ds.id)
            else:
                out["keyframes"] = self.builtin[pid]["keyframes"]
            return out
        return self.store.get_path(pid)

    def listing(self) -> list[dict]:
        return [self.builtin_summary(p) for p in self.builtin] + self.store.list_paths()

    def create(self, body: FlightPathBody, ds: Dataset | None) -> dict:
        if body.space == "volume" and ds is None:
            raise invalid("volume-space keyframes need a dataset to be placed around")
        keyframes = world_keyframes(body, ds.box() if ds else None)
        cameras.FlightPath(keyframes)  # times increase, cameras valid
        return self.store.create_path(body.name, keyframes, ds.id if ds else None)

    def rename(self, pid: str, name: str) -> dict:
        check_id(pid, "flight path")
        if pid in self.builtin:
            raise conflict(f"'{pid}' is a built-in flight path and cannot be renamed")
        return self.store.rename_path(pid, name)

    def delete(self, pid: str) -> None:
        check_id(pid, "flight path")
        if pid in self.builtin:
            raise conflict(f"'{pid}' is a built-in flight path and cannot be deleted")
        self.store.delete_path(pid)
