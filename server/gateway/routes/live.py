"""Live sessions: binary protobuf (session.proto) on the WebSocket at /ws."""
from __future__ import annotations

from fastapi import APIRouter, WebSocket

from ..deps import ServiceDep, authorised, same_site
from ..session import Session

router = APIRouter(tags=["live sessions"])


@router.websocket("/ws")
async def live(websocket: WebSocket, service: ServiceDep):
    if not same_site(service.config, websocket):
        await websocket.close(code=1008, reason="this origin may not open a session")
        return
    if not authorised(service.config, websocket):
        await websocket.close(code=1008, reason="a valid bearer token is required")
        return
    await websocket.accept()
    await Session(service, websocket).run()
