"""The datasets of the data directory, with their histograms and first views, and their slices."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from .. import gradients, slices
from ..deps import ServiceDep
from ..errors import invalid

router = APIRouter(prefix="/datasets", tags=["datasets"])

# One per process: it bounds the open voxel maps and the slicing threads of all the apps in it.
slicer = slices.Slicer()
gradient_histograms = gradients.GradientHistograms(slicer.voxels)


@router.get("")
async def list_datasets(service: ServiceDep):
    service.datasets.refresh()
    return {"datasets": [d.details(service.core.orbit) for d in service.datasets.all()]}


@router.get("/{dataset_id}")
async def get_dataset(dataset_id: str, service: ServiceDep):
    return service.datasets.get(dataset_id).details(service.core.orbit)


@router.get("/{dataset_id}/gradient-histogram")
async def get_gradient_histogram(dataset_id: str, service: ServiceDep):
    """The histogram of the gradient's magnitude (value per unit length, the unit of a transfer
    function's gradient_opacity) over a bounded lattice of voxels: gradients.py."""
    return await gradient_histograms.get(service.datasets.get(dataset_id))


@router.get("/{dataset_id}/slice", response_class=Response,
            responses={200: {"content": {t: {} for t in slices.IMAGE_TYPES.values()}}})
async def get_slice(dataset_id: str, service: ServiceDep, axis: str = "z", index: int | None = None,
                    position: float | None = None, format: str = "png", quality: int = 90,
                    tf: str = "grayscale", window: str | None = None):
    """One plane of voxels across `axis`, at `index` or at the world `position` along it (the
    middle one where neither is given), one pixel a voxel: columns along the lower in-plane axis,
    rows down the higher. The headers say the plane and the spacing across and down, which is
    the image's aspect. Colours: the preset `tf`'s colour map spread over `window` LO,HI (voxel
    values; the preset's own span where not given), or a label map preset's colour of each id."""
    ds = service.datasets.get(dataset_id)
    p = slices.plane(ds, axis, index, position)
    if format not in slices.IMAGE_TYPES:
        raise invalid(f"format must be png or jpeg, not '{format[:16]}'")
    service.check_quality(quality)
    colors, span = slices.colouring(service.presets.get(tf, ds.bits), window)
    image = await slicer.image(ds, p, colors, span, format, quality,
                               service.config.max_width * service.config.max_height)
    headers = p.headers(ds)
    if span is not None:
        headers["X-Slice-Window"] = f"{span[0]:g},{span[1]:g}"
    return Response(image, media_type=slices.IMAGE_TYPES[format], headers=headers)
