"""Live sessions on the WebSocket: `Session` (session.py) runs the loops and dispatches client
messages; the scene it shows (scene.py), what it renders next (planner.py) by the resolution
ladder (ladder.py), flight-path playback (playback.py) and the flood guard (flood.py) are its
parts."""
from .session import Session

__all__ = ["Session"]
