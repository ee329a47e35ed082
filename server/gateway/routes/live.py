"""Live sessions: binary protobuf (session.proto) on the WebSocket at /ws."""
from __future__ import annotations

from fastapi import APIRouter, WebSocket

from ..deps import ServiceDep, authorised, same_site
from ..session import Session

router = APIRouter(tags=["live sessions"])

TRY_AGAIN_LATER = 1013  # the WebSocket close code (RFC 6455 registry)


@router.websocket("/ws")
async def live(websocket: WebSocket, service: ServiceDep):
    if not same_site(service.config, websocket):
        await websocket.close(code=1008, reason="this origin may not open a session")
        return
    if not authorised(service.config, websocket):
        await websocket.close(code=1008, reason="a valid bearer token is required")
        return
    limit = service.config.max_sessions
    if len(service.sessions) >= limit:
        # Accepted, then closed: a close before the accept reaches a browser as an HTTP 403,
        # without the code that says to try again.
        await websocket.accept()
        await websocket.close(code=TRY_AGAIN_LATER,
                              reason=f"the gateway serves {limit} sessions at most; try again later")
        return
    session = Session(service, websocket)
    service.sessions.add(session)  # counted from now: the accept lets other connections in
    try:
        await websocket.accept()
        await session.run()
    finally:
        service.sessions.discard(session)
