"""The flood guard of a session: beyond `limit` messages in a second, the rest of that second is
coalesced (cameras replace each other, anything else is dropped); `close_after` such seconds in
a row close the session. Pure logic: the caller gives the time."""
from __future__ import annotations


class FloodGuard:
    def __init__(self, limit: int, now: float, close_after: int = 3):
        self.limit, self.close_after = limit, close_after
        self.flooded_seconds = 0  # in a row, up to the last second that ended
        self._window_start, self._window_count = now, 0

    def count(self, now: float) -> bool:
        """One message at `now` (seconds, any steady clock): False beyond the limit."""
        if now - self._window_start >= 1:
            over = self._window_count > self.limit
            self.flooded_seconds = self.flooded_seconds + 1 if over else 0
            self._window_start, self._window_count = now, 0
            if self.closing:
                return False
        self._window_count += 1
        return self._window_count <= self.limit

    @property
    def closing(self) -> bool:
        return self.flooded_seconds >= self.close_after

    def reason(self) -> str:
        return f"message flood: over {self.limit} messages a second for {self.close_after} s"
