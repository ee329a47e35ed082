"""The gateway's FastAPI application: the shared objects, the error replies, the middleware (CORS,
the body limit, the bearer token) and the routers (routes/). Run with `python -m gateway` from
server/ (see __main__.py), or uvicorn's factory mode on create_app."""
from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.trustedhost import TrustedHostMiddleware
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from .body_limit import BodyLimit
from .cluster import Cluster
from .config import Config
from .deps import token_refusal
from .errors import ApiError, invalid
from .ingestions import Ingestions
from .jobs import Jobs
from .protocol import render
from .routes import (API, datasets, flightpaths, health, ingestions, jobs, live, presets, snapshots,
                     views)
from .service import Service

log = logging.getLogger("rendasunder.gateway")


def error_response(e: ApiError) -> JSONResponse:
    headers = {"Retry-After": "1"} if e.code in (render.ERROR_CODE_UNAVAILABLE,
                                                 render.ERROR_CODE_OVERLOADED) else None
    if e.code == render.ERROR_CODE_UNAUTHORIZED:
        headers = {"WWW-Authenticate": "Bearer"}
    return JSONResponse(e.body(), status_code=e.status, headers=headers)


def add_error_handlers(app: FastAPI) -> None:
    """Every failure becomes {"error": {"code", "message"}} with a stable code, never a stack
    trace; request validation fails as invalid_request, naming the first bad field."""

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


def create_app(config: Config | None = None, cluster: Cluster | None = None) -> FastAPI:
    """`cluster`: the coordinator connection, made from the configuration when not given."""
    config = config or Config.from_env()
    service = Service(config, cluster)
    job_queue, ingestion_runs = Jobs(service), Ingestions(service)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await service.start()
        await job_queue.start()
        yield
        await ingestion_runs.stop()
        await job_queue.stop()
        await service.stop()

    app = FastAPI(title="RendAsunder", version="1", lifespan=lifespan,
                  description="Interactive volume rendering: live sessions on /ws, snapshots, "
                              "datasets, transfer-function presets, flight paths, offline renders and "
                              "views (links).")
    app.state.service, app.state.jobs, app.state.ingestions = service, job_queue, ingestion_runs
    add_error_handlers(app)

    # The middleware added last runs first: trusted hosts, CORS, the body limit, the token.
    @app.middleware("http")
    async def require_token(request: Request, call_next):
        p = request.url.path
        # The API and /metrics need the token; /readyz adds the operators' detail with it.
        if p.startswith(API) or p in ("/metrics", "/readyz"):
            why = token_refusal(config, request, required=p != "/readyz")
            if why:
                return error_response(ApiError(render.ERROR_CODE_UNAUTHORIZED, why))
        return await call_next(request)

    app.add_middleware(BodyLimit, max_bytes=config.max_body_bytes)
    # Outside the token check: a browser's preflight carries no token, and a browser reads an
    # answer (a 401 or a 413 too) only with the CORS headers on it.
    if config.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=config.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])
    # Outermost: a request for another host name (DNS rebinding) is not ours at all.
    if config.allowed_hosts:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=config.allowed_hosts)

    app.include_router(health.router)
    for module in (datasets, snapshots, presets, ingestions, flightpaths, jobs, views):
        app.include_router(module.router, prefix=API)
    app.include_router(live.router)

    # The browser client, last: it takes every path the routes above do not.
    if (config.client_dir / "index.html").exists():
        app.mount("/", StaticFiles(directory=config.client_dir, html=True), name="client")
    else:
        @app.get("/", response_class=HTMLResponse, include_in_schema=False)
        async def index():
            return ("<!doctype html><title>RendAsunder</title><h1>RendAsunder gateway</h1>"
                    "<p>The browser client is not built (client-web/dist). The API is at "
                    "<a href='/docs'>/docs</a>; live sessions at <code>/ws</code>.</p>")

    return app
