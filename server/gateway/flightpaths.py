"""Flight paths as the REST routes, the sessions and the offline jobs see them: saved ones from
the store (world space) and the thesis' suites, built in and read-only (volume space, placed
around whichever dataset they are played on)."""
from __future__ import annotations

from . import cameras
from .datasets import Dataset, check_id
from .errors import invalid
from .store import conflict


def builtin_summary(service, pid: str) -> dict:
    doc = service.builtin_paths[pid]
    frames = doc["keyframes"]
    return {"id": pid, "name": doc.get("name", pid), "description": doc.get("description", ""),
            "dataset": None, "builtin": True, "space": doc.get("space", "world"),
            "frames": len(frames), "duration": float(frames[-1].get("t", (len(frames) - 1) / 30))}


def resolve(service, pid: str, ds: Dataset) -> list[dict]:
    """World-space keyframes of a path for a dataset."""
    check_id(pid, "flight path")
    if pid in service.builtin_paths:
        return cameras.keyframes_from_json(service.builtin_paths[pid], ds.box())
    return service.store.get_path(pid)["keyframes"]


def get(service, pid: str, ds: Dataset | None) -> dict:
    check_id(pid, "flight path")
    if pid in service.builtin_paths:
        out = builtin_summary(service, pid)
        if ds is not None:
            out.update(keyframes=resolve(service, pid, ds), space="world", dataset=ds.id)
        else:
            out["keyframes"] = service.builtin_paths[pid]["keyframes"]
        return out
    return service.store.get_path(pid)


def listing(service) -> list[dict]:
    return [builtin_summary(service, p) for p in service.builtin_paths] + service.store.list_paths()


def create(service, body: dict) -> dict:
    if not isinstance(body, dict):
        raise invalid("a flight path is a JSON object {name, keyframes, dataset?}")
    dataset = body.get("dataset")
    ds = service.datasets.get(dataset) if dataset is not None else None
    box = ds.box() if ds else None
    if body.get("space", "world") == "volume" and box is None:
        raise invalid("volume-space keyframes need a dataset to be placed around")
    doc = {"space": body.get("space", "world"), "keyframes": body.get("keyframes"),
           "fov": body.get("fov", 30)}
    keyframes = cameras.keyframes_from_json(doc, box)
    cameras.FlightPath(keyframes)  # times increase, cameras valid
    return service.store.create_path(body.get("name"), keyframes, dataset)


def rename(service, pid: str, name) -> dict:
    check_id(pid, "flight path")
    if pid in service.builtin_paths:
        raise conflict(f"'{pid}' is a built-in flight path and cannot be renamed")
    return service.store.rename_path(pid, name)


def delete(service, pid: str) -> None:
    check_id(pid, "flight path")
    if pid in service.builtin_paths:
        raise conflict(f"'{pid}' is a built-in flight path and cannot be deleted")
    service.store.delete_path(pid)
