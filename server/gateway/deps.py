"""What the routes are given: the objects create_app makes once, as FastAPI dependencies
(`def route(service: ServiceDep)`), and the bearer-token check."""
from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from .config import Config
from .datasets import Catalogue
from .flightpaths import FlightPaths
from .ingestions import Ingestions
from .jobs import Jobs
from .service import Service
from .store import Store
from .transfer_functions import Presets


def get_service(connection: HTTPConnection) -> Service:
    return connection.app.state.service


ServiceDep = Annotated[Service, Depends(get_service)]


def get_datasets(service: ServiceDep) -> Catalogue:
    return service.datasets


def get_presets(service: ServiceDep) -> Presets:
    return service.presets


def get_store(service: ServiceDep) -> Store:
    return service.store


def get_flightpaths(service: ServiceDep) -> FlightPaths:
    return service.flightpaths


def get_jobs(connection: HTTPConnection) -> Jobs:
    return connection.app.state.jobs


def get_ingestions(connection: HTTPConnection) -> Ingestions:
    return connection.app.state.ingestions


DatasetsDep = Annotated[Catalogue, Depends(get_datasets)]
PresetsDep = Annotated[Presets, Depends(get_presets)]
StoreDep = Annotated[Store, Depends(get_store)]
FlightPathsDep = Annotated[FlightPaths, Depends(get_flightpaths)]
JobsDep = Annotated[Jobs, Depends(get_jobs)]
IngestionsDep = Annotated[Ingestions, Depends(get_ingestions)]


def same_site(config: Config, connection: HTTPConnection) -> bool:
    """Whether a browser's WebSocket comes from the gateway's own page or an allowed origin
    (RENDASUNDER_CORS_ORIGINS). Browsers send Origin on every WebSocket and a page cannot forge
    it, so a page on another site cannot open a session and read the frames; clients that are
    not browsers send none."""
    origin = connection.headers.get("origin")
    if origin is None:
        return True
    host = connection.headers.get("host", "")
    own = {f"http://{host}", f"https://{host}"}
    return origin in own or origin in config.cors_origins


def bearer(connection: HTTPConnection) -> str | None:
    """The token in the Authorization header (`Bearer ...`), or None."""
    given = connection.headers.get("authorization", "")
    return given[7:] if given.lower().startswith("bearer ") else None


def valid(config: Config, given: str | None) -> bool:
    """Whether `given` is the configured token. The comparison takes the same time wherever the
    two differ, so the answer's timing does not spell the token out byte by byte."""
    return given is not None and hmac.compare_digest(given.encode(), config.token.encode())


def authenticated(config: Config, connection: HTTPConnection) -> bool:
    """Whether the caller showed the configured token in the Authorization header: never when no
    token is configured, since then nobody has (where `authorised` lets everyone in)."""
    return bool(config.token) and valid(config, bearer(connection))


def token_refusal(config: Config, connection: HTTPConnection, *, required=True) -> str | None:
    """Why a request is refused, or None to let it in; anyone gets in when no token is configured.
    The token goes in the Authorization header; only a WebSocket may carry it as `?token=`, since
    browsers cannot set headers there. Anywhere else a URL with the token ends up in access logs,
    browser history and Referer headers, so it is refused even beside a good header, for the
    client to learn the right way at once. `required=False`: a route the token only adds to
    (/readyz) refuses it in the query but lets in a request without it."""
    if not config.token:
        return None
    if connection.scope["type"] == "websocket":
        given = bearer(connection)
        if valid(config, given if given is not None else connection.query_params.get("token")):
            return None
        return "a valid bearer token is required"
    if "token" in connection.query_params:
        return ("the token goes in the Authorization: Bearer header, not in the query string "
                "(?token= is accepted only on /ws)")
    if required and not valid(config, bearer(connection)):
        return "a valid bearer token is required in the Authorization: Bearer header"
    return None


def authorised(config: Config, connection: HTTPConnection) -> bool:
    """Whether a request that needs the token may come in: the token check as a yes or no."""
    return token_refusal(config, connection) is None
