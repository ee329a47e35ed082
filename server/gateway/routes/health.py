"""Liveness, readiness (the default dataset renders through the cluster) and Prometheus metrics.

/healthz and /readyz answer without the token, for load balancers and probes, so they say only
what a load balancer needs: the readiness probe's own message names the coordinator's endpoint or
the data folder, and the default dataset's id may name a patient. That detail is for a caller
with the token."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response
from starlette.requests import Request

from ..deps import ServiceDep, authenticated
from ..service import Service

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz():
    return {"status": "ok"}


def coarse_reason(service: Service) -> str:
    if not service.cluster.connected:
        return "the render cluster is not connected"
    return "the default dataset has not rendered through the cluster"


@router.get("/readyz")
async def readyz(request: Request, service: ServiceDep):
    body: dict = {"ready": service.ready}
    if not service.ready:
        body["reason"] = coarse_reason(service)
    if authenticated(service.config, request):
        body["detail"] = {"cluster": service.cluster.connected,
                          "dataset": service.config.default_dataset,
                          "probe": service.ready_reason or "renders"}
    return JSONResponse(body, status_code=200 if service.ready else 503,
                        headers=None if service.ready else {"Retry-After": "1"})


@router.get("/metrics")
async def metrics(service: ServiceDep):
    return Response(service.metrics.text(), media_type="text/plain; version=0.0.4")
