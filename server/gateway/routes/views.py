"""Views: the long states of links to a view, kept under a short id (`#view=ID` in the page's URL)."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request

from ..deps import StoreDep
from ..views import MAX_VIEW_BYTES, Views

router = APIRouter(prefix="/views", tags=["views"])


def get_views(store: StoreDep) -> Views:
    return Views(store)


ViewsDep = Annotated[Views, Depends(get_views)]

VIEW_BODY = {"requestBody": {"required": True, "content": {"application/json": {"schema": {
    "type": "object", "description": "a view as client-web/src/urlstate.ts writes it (views.View)"}}}}}


@router.post("", status_code=201, openapi_extra=VIEW_BODY)
async def save_view(request: Request, views: ViewsDep):
    """Keeps a view (at most MAX_VIEW_BYTES of JSON) and answers its id; the same view gives the
    same id."""
    body = b""
    async for piece in request.stream():
        body += piece
        if len(body) > MAX_VIEW_BYTES:
            break  # views.parse refuses it, without reading the rest
    return {"id": views.save(body)}


@router.get("/{view_id}")
async def get_view(view_id: str, views: ViewsDep):
    return views.get(view_id)
