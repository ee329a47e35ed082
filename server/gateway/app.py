"""The gateway's HTTP and WebSocket routes (FastAPI). Run with
`python -m gateway` from server/ (see __main__.py), or uvicorn's factory mode on create_app."""
from __future__ import annotations

import hmac
import logging
import math
from contextlib import asynccontextmanager
from typing import Any, Literal

from fastapi import FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import cameras, flightpaths
from .config import Config
from .datasets import check_id
from .errors import ApiError, invalid
from .ingestions import IngestionBody, Ingestions
from .jobs import Jobs
from .protocol import render
from .service import Service
from .session import Session

log = logging.getLogger("rendasunder.gateway")

API = "/api/v1"
IMAGE_TYPES = {"png": "image/png", "jpeg": "image/jpeg"}


class CameraBody(BaseModel):
    eye: list[float] = Field(min_length=3, max_length=3)
    center: list[float] = Field(min_length=3, max_length=3)
    up: list[float] = Field(min_length=3, max_length=3)
    fov: float = 30
    ortho_height: float = 0
    near: float = 0


class ClipBody(BaseModel):
    normal: list[float] = Field(min_length=3, max_length=3)
    offset: float = 0


class SnapshotBody(BaseModel):
    camera: CameraBody
    tf: str | dict[str, Any] | None = Field(None, description="a preset name or the CLI's JSON form")
    width: int = 800
    height: int = 600
    format: Literal["png", "jpeg"] = "png"
    quality: int = 90
    step: float | None = None
    shading: bool = False
    mode: Literal["composite", "mip"] = "composite"
    clip: ClipBody | None = Field(None, description="keep the world points p with dot(normal, p) <= offset")


def create_app(config: Config | None = None) -> FastAPI:
    config = config or Config.from_env()
    service = Service(config)
    jobs = Jobs(service)
    ingestions = Ingestions(service)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await service.start()
        await jobs.start()
        yield
        await ingestions.stop()
        await jobs.stop()
        await service.stop()

    app = FastAPI(title="RendAsunder", version="1", lifespan=lifespan,
                  description="Interactive volume rendering: live sessions on /ws, snapshots, "
                              "datasets, transfer-function presets, flight paths and offline renders.")
    app.state.service, app.state.jobs, app.state.ingestions = service, jobs, ingestions
    if config.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=config.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])

    # -- errors: stable codes, never a stack trace ---------------------------------------------

    def error_response(e: ApiError) -> JSONResponse:
        headers = {"Retry-After": "1"} if e.code in (render.ERROR_CODE_UNAVAILABLE,
                                                     render.ERROR_CODE_OVERLOADED) else None
        if e.code == render.ERROR_CODE_UNAUTHORIZED:
            headers = {"WWW-Authenticate": "Bearer"}
        return JSONResponse(e.body(), status_code=e.status, headers=headers)

    @app.exception_handler(ApiError)
    async def on_api_error(request: Request, e: ApiError):
        return error_response(e)

    @app.exception_handler(RequestValidationError)
    async def on_validation_error(request: Request, e: RequestValidationError):
        first = e.errors()[0] if e.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()) if p != "body")
        return error_response(invalid(f"{where}: {first.get('msg', 'invalid')}" if where
                                      else first.get("msg", "invalid request")))

    @app.exception_handler(StarletteHTTPException)
    async def on_http_error(request: Request, e: StarletteHTTPException):
        code = {404: render.ERROR_CODE_NOT_FOUND, 405: render.ERROR_CODE_INVALID_REQUEST}.get(
            e.status_code, render.ERROR_CODE_INVALID_REQUEST)
        return JSONResponse(ApiError(code, str(e.detail)).body(), status_code=e.status_code)

    @app.exception_handler(Exception)
    async def on_bug(request: Request, e: Exception):
        log.exception("internal error on %s", request.url.path)
        return error_response(ApiError(render.ERROR_CODE_INTERNAL, "internal error (logged)"))

    # -- the bearer token ----------------------------------------------------------------------

    def authorised(headers, query) -> bool:
        if not config.token:
            return True
        given = headers.get("authorization", "")
        given = given[7:] if given.lower().startswith("bearer ") else query.get("token", "")
        return hmac.compare_digest(given.encode(), config.token.encode())

    @app.middleware("http")
    async def require_token(request: Request, call_next):
        p = request.url.path
        if (p.startswith(API) or p == "/metrics") and not authorised(request.headers, request.query_params):
            return error_response(ApiError(render.ERROR_CODE_UNAUTHORIZED,
                                           "a valid bearer token is required"))
        return await call_next(request)

    # -- health ----------------------------------------------------------------------------------

    @app.get("/healthz", tags=["health"])
    async def healthz():
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"])
    async def readyz():
        body = {"ready": service.ready, "cluster": service.cluster.connected,
                "dataset": config.default_dataset}
        if not service.ready:
            body["reason"] = service.ready_reason
        return JSONResponse(body, status_code=200 if service.ready else 503,
                            headers=None if service.ready else {"Retry-After": "1"})

    @app.get("/metrics", tags=["health"])
    async def metrics():
        return Response(service.metrics.text(), media_type="text/plain; version=0.0.4")

    # -- datasets and presets ------------------------------------------------------------------

    @app.get(f"{API}/datasets", tags=["datasets"])
    async def list_datasets():
        service.datasets.refresh()
        return {"datasets": [d.details() for d in service.datasets.all()]}

    @app.get(f"{API}/datasets/{{dataset_id}}", tags=["datasets"])
    async def get_dataset(dataset_id: str):
        return service.datasets.get(dataset_id).details()

    @app.post(f"{API}/ingestions", tags=["datasets"], status_code=202)
    async def create_ingestion(body: IngestionBody, response: Response):
        """Converts files of the data directory into a new dataset (rendasunder-ingest)."""
        out = await ingestions.create(body)
        response.headers["Location"] = f"{API}/ingestions/{out['id']}"
        return out

    @app.get(f"{API}/ingestions", tags=["datasets"])
    async def list_ingestions():
        return {"ingestions": ingestions.all()}

    @app.get(f"{API}/ingestions/{{ingestion_id}}", tags=["datasets"])
    async def get_ingestion(ingestion_id: str):
        return ingestions.get(check_id(ingestion_id, "ingestion"))

    @app.get(f"{API}/presets", tags=["transfer functions"])
    async def presets(bits: int = 8):
        if bits not in (8, 16):
            raise invalid("bits must be 8 or 16")
        return {"presets": service.presets.all(bits)}

    @app.get(f"{API}/presets/{{name}}", tags=["transfer functions"])
    async def preset(name: str, bits: int = 8):
        if bits not in (8, 16):
            raise invalid("bits must be 8 or 16")
        return service.presets.get(name, bits)

    # -- snapshots -------------------------------------------------------------------------------

    async def snapshot(ds_id: str, camera: dict, tf, width: int, height: int, fmt: str,
                       quality: int, step=None, shading=False, mode="composite",
                       clip=None) -> Response:
        ds = service.datasets.get(ds_id)
        camera = cameras.validate(camera)
        if fmt not in IMAGE_TYPES:
            raise invalid(f"format must be png or jpeg, not '{str(fmt)[:16]}'")
        service.check_quality(quality)
        settings = service.settings(width, height, step=step, shading=shading, mode=mode, clip=clip)
        frame = await service.render(ds, camera, settings, service.transfer_function(tf, ds),
                                     png=fmt == "png", quality=quality, session="rest")
        return Response(frame.image, media_type=IMAGE_TYPES[fmt],
                        headers={"X-Render-Ms": f"{frame.stats.ms:.2f}"})

    @app.get(f"{API}/datasets/{{dataset_id}}/snapshot", tags=["snapshots"],
             response_class=Response,
             responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}})
    async def snapshot_get(dataset_id: str, azimuth: float = 30, elevation: float = 20,
                           distance: float = 3, fov: float = 30, width: int = 800,
                           height: int = 600, format: str = "png", quality: int = 90,
                           tf: str = "grayscale", shading: bool = False,
                           mode: str = "composite", step: float | None = None):
        """An orbit view: azimuth about +Y from +Z, elevation towards +Y, distance in half
        diagonals of the volume (the CLI's --orbit)."""
        if not all(math.isfinite(v) for v in (azimuth, elevation, distance, fov)):
            raise invalid("azimuth, elevation, distance and fov must be finite numbers")
        if not distance > 0:
            raise invalid("distance must be positive")
        ds = service.datasets.get(dataset_id)
        return await snapshot(ds.id, cameras.orbit(ds.box(), azimuth, elevation, distance, fov),
                              tf, width, height, format, quality, step, shading, mode)

    @app.post(f"{API}/datasets/{{dataset_id}}/snapshot", tags=["snapshots"],
              response_class=Response,
              responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}})
    async def snapshot_post(dataset_id: str, body: SnapshotBody):
        """A full camera (world units, the CLI's --eye/--center/--up/--fov) and transfer function."""
        clip = (body.clip.normal, body.clip.offset) if body.clip else None
        return await snapshot(dataset_id, body.camera.model_dump(), body.tf, body.width,
                              body.height, body.format, body.quality, body.step, body.shading,
                              body.mode, clip)

    # -- flight paths ----------------------------------------------------------------------------

    @app.get(f"{API}/flightpaths", tags=["flight paths"])
    async def list_paths():
        return {"flightpaths": flightpaths.listing(service)}

    @app.post(f"{API}/flightpaths", tags=["flight paths"], status_code=201)
    async def create_path(body: dict[str, Any]):
        return flightpaths.create(service, body)

    @app.get(f"{API}/flightpaths/{{path_id}}", tags=["flight paths"])
    async def get_path(path_id: str, dataset: str | None = None):
        ds = service.datasets.get(dataset) if dataset else None
        return flightpaths.get(service, path_id, ds)

    @app.patch(f"{API}/flightpaths/{{path_id}}", tags=["flight paths"])
    async def rename_path(path_id: str, body: dict[str, Any]):
        return flightpaths.rename(service, path_id, body.get("name"))

    @app.delete(f"{API}/flightpaths/{{path_id}}", tags=["flight paths"], status_code=204)
    async def delete_path(path_id: str):
        flightpaths.delete(service, path_id)
        return Response(status_code=204)

    # -- offline render jobs ---------------------------------------------------------------------

    @app.post(f"{API}/jobs", tags=["offline renders"], status_code=201)
    async def create_job(body: dict[str, Any]):
        return jobs.create(body)

    @app.get(f"{API}/jobs", tags=["offline renders"])
    async def list_jobs():
        return {"jobs": [jobs.describe(j) for j in service.store.list_jobs()]}

    @app.get(f"{API}/jobs/{{job_id}}", tags=["offline renders"])
    async def get_job(job_id: str):
        return jobs.describe(service.store.get_job(check_id(job_id, "job")))

    @app.delete(f"{API}/jobs/{{job_id}}", tags=["offline renders"])
    async def cancel_job(job_id: str):
        return jobs.cancel(check_id(job_id, "job"))

    @app.get(f"{API}/jobs/{{job_id}}/frames.zip", tags=["offline renders"])
    async def job_zip(job_id: str):
        return FileResponse(jobs.output(check_id(job_id, "job"), "frames.zip"),
                            media_type="application/zip", filename=f"{job_id}.zip")

    @app.get(f"{API}/jobs/{{job_id}}/video.mp4", tags=["offline renders"])
    async def job_video(job_id: str):
        return FileResponse(jobs.output(check_id(job_id, "job"), "video.mp4"),
                            media_type="video/mp4", filename=f"{job_id}.mp4")

    # -- live sessions ---------------------------------------------------------------------------

    @app.websocket("/ws")
    async def ws(websocket: WebSocket):
        if not authorised(websocket.headers, websocket.query_params):
            await websocket.close(code=1008, reason="a valid bearer token is required")
            return
        await websocket.accept()
        await Session(service, websocket).run()

    # -- the browser client ----------------------------------------------------------------------

    if (config.client_dir / "index.html").exists():
        app.mount("/", StaticFiles(directory=config.client_dir, html=True), name="client")
    else:
        @app.get("/", response_class=HTMLResponse, include_in_schema=False)
        async def index():
            return ("<!doctype html><title>RendAsunder</title><h1>RendAsunder gateway</h1>"
                    "<p>The browser client is not built (client-web/dist). The API is at "
                    "<a href='/docs'>/docs</a>; live sessions at <code>/ws</code>.</p>")

    return app
