"""Snapshots: one PNG or JPEG of a dataset, from an orbit (GET) or a full camera (POST)."""
from __future__ import annotations

import math

from fastapi import APIRouter
from fastapi.responses import Response

from .. import cameras
from ..deps import ServiceDep
from ..domain import Camera, Clip, ClipBox
from ..errors import invalid
from ..models import SnapshotBody, TransferFunctionField
from ..service import Service

router = APIRouter(prefix="/datasets", tags=["snapshots"])

IMAGE_TYPES = {"png": "image/png", "jpeg": "image/jpeg"}
IMAGE_RESPONSES = {200: {"content": {t: {} for t in IMAGE_TYPES.values()}}}


async def snapshot(service: Service, dataset_id: str, camera: Camera, tf: TransferFunctionField,
                   width: int | None, height: int | None, fmt: str, quality: int,
                   step: float | None = None, shading: bool | None = None,
                   mode: str = "composite", clip: Clip | None = None, accumulate: int = 1,
                   clip_box: ClipBox | None = None, filter: str = "linear") -> Response:
    ds = service.datasets.get(dataset_id)
    if ds.labels is not None:  # a label map unless asked otherwise: its labels, shaded
        tf = ds.default_preset if tf is None else tf
        shading = ds.default_shading if shading is None else shading
    camera = cameras.validate(camera)
    if fmt not in IMAGE_TYPES:
        raise invalid(f"format must be png or jpeg, not '{str(fmt)[:16]}'")
    service.check_quality(quality)
    service.check_accumulate(accumulate)
    width, height = service.size(width, height)
    settings = service.settings(width, height, step=step, shading=shading, mode=mode, clip=clip,
                                clip_box=clip_box, filter=filter)
    frame = await service.render(ds, camera, settings, service.transfer_function(tf, ds),
                                 png=fmt == "png", quality=quality, session="rest",
                                 accumulate=accumulate)
    return Response(frame.image, media_type=IMAGE_TYPES[fmt],
                    headers={"X-Render-Ms": f"{frame.stats.ms:.2f}"})


@router.get("/{dataset_id}/snapshot", response_class=Response, responses=IMAGE_RESPONSES)
async def snapshot_get(dataset_id: str, service: ServiceDep, azimuth: float | None = None,
                       elevation: float | None = None, distance: float | None = None,
                       fov: float = 30, width: int | None = None, height: int | None = None,
                       format: str = "png", quality: int = 90, tf: str | None = None,
                       shading: bool | None = None, mode: str = "composite",
                       step: float | None = None,
                       accumulate: int = 1, filter: str = "linear"):
    """An orbit view: azimuth about +Y from +Z, elevation towards +Y (about superior from
    anterior, towards superior, for a dataset with an orientation), distance in half
    diagonals of the volume (the CLI's --orbit); the core's first view and image size where
    not given. `accumulate` N: the mean of N jittered frames, without sampling grain. Without
    `tf` and `shading`: grayscale unshaded, or for a label map its labels preset, shaded.
    `filter`: linear (trilinear), or tricubic (the B-spline: smooth surfaces, 8x the reads)."""
    o = service.core.orbit
    azimuth = o.azimuth if azimuth is None else azimuth
    elevation = o.elevation if elevation is None else elevation
    distance = o.distance if distance is None else distance
    if not all(math.isfinite(v) for v in (azimuth, elevation, distance, fov)):
        raise invalid("azimuth, elevation, distance and fov must be finite numbers")
    if not distance > 0:
        raise invalid("distance must be positive")
    ds = service.datasets.get(dataset_id)
    return await snapshot(service, ds.id, ds.orbit(azimuth, elevation, distance, fov),
                          tf, width, height, format, quality, step, shading, mode,
                          accumulate=accumulate, filter=filter)


@router.post("/{dataset_id}/snapshot", response_class=Response, responses=IMAGE_RESPONSES)
async def snapshot_post(dataset_id: str, body: SnapshotBody, service: ServiceDep):
    """A full camera (world units, the CLI's --eye/--center/--up/--fov) and transfer function."""
    shading = body.shading if "shading" in body.model_fields_set else None  # the dataset's default
    return await snapshot(service, dataset_id, body.camera, body.tf, body.width, body.height,
                          body.format, body.quality, body.step, shading, body.mode, body.clip,
                          body.accumulate, body.clip_box, body.filter)
