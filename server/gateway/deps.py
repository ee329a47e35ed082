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


def authorised(config: Config, connection: HTTPConnection) -> bool:
    """The bearer token, from the Authorization header or (for browsers' WebSockets, which cannot
    set headers) the `token` query parameter; anyone when no token is configured."""
    if not config.token:
        return True
    given = connection.headers.get("authorization", "")
    given = given[7:] if given.lower().startswith("bearer ") else connection.query_params.get("token", "")
    return hmac.compare_digest(given.encode(), config.token.encode())
