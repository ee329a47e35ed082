"""The gateway's HTTP and WebSocket routes, one APIRouter per module; app.py includes them, the
REST ones under API."""

API = "/api/v1"
