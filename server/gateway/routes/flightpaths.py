"""Flight paths: the built-in suites and saved ones, which the live sessions play and the offline
jobs render."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ..deps import DatasetsDep, FlightPathsDep
from ..models import FlightPathBody, RenameBody

router = APIRouter(prefix="/flightpaths", tags=["flight paths"])


@router.get("")
async def list_paths(paths: FlightPathsDep):
    return {"flightpaths": paths.listing()}


@router.post("", status_code=201)
async def create_path(body: FlightPathBody, paths: FlightPathsDep, datasets: DatasetsDep):
    ds = datasets.get(body.dataset) if body.dataset is not None else None
    return paths.create(body, ds)


@router.get("/{path_id}")
async def get_path(path_id: str, paths: FlightPathsDep, datasets: DatasetsDep,
                   dataset: str | None = None):
    """With `dataset`, a built-in path's keyframes placed around that dataset, in world space."""
    return paths.get(path_id, datasets.get(dataset) if dataset else None)


@router.patch("/{path_id}")
async def rename_path(path_id: str, body: RenameBody, paths: FlightPathsDep):
    return paths.rename(path_id, body.name)


@router.delete("/{path_id}", status_code=204)
async def delete_path(path_id: str, paths: FlightPathsDep):
    paths.delete(path_id)
    return Response(status_code=204)
