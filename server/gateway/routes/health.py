"""Liveness, readiness (the default dataset renders through the cluster) and Prometheus metrics."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from ..deps import ServiceDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz():
    return {"status": "ok"}


@router.get("/readyz")
async def readyz(service: ServiceDep):
    body = {"ready": service.ready, "cluster": service.cluster.connected,
            "dataset": service.config.default_dataset}
    if not service.ready:
        body["reason"] = service.ready_reason
    return JSONResponse(body, status_code=200 if service.ready else 503,
                        headers=None if service.ready else {"Retry-After": "1"})


@router.get("/metrics")
async def metrics(service: ServiceDep):
    return Response(service.metrics.text(), media_type="text/plain; version=0.0.4")
