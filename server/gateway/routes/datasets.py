"""The datasets of the data directory, with their histograms and first views."""
from __future__ import annotations

from fastapi import APIRouter

from ..deps import ServiceDep

router = APIRouter(prefix="/datasets", tags=["datasets"])


@router.get("")
async def list_datasets(service: ServiceDep):
    service.datasets.refresh()
    return {"datasets": [d.details(service.core.orbit) for d in service.datasets.all()]}


@router.get("/{dataset_id}")
async def get_dataset(dataset_id: str, service: ServiceDep):
    return service.datasets.get(dataset_id).details(service.core.orbit)
