"""When a host says HELLO again to a device that has not answered: at once, then after `first`
seconds, twice as long each time up to `most`. A board that was just reset answers within
milliseconds once it is up (a HELLO that came while it still booted was dropped), and one that is
not there is not flooded. Shared by the stream session and the firmware updater."""
from __future__ import annotations

HELLO_RETRY_FIRST_S = 0.025


class HelloBackoff:
    def __init__(self, most_s: float, first_s: float = HELLO_RETRY_FIRST_S) -> None:
        self._next = float("-inf")
        self._wait = first_s
        self._most = most_s

    def due(self, now: float) -> bool:
        """True when a HELLO is due at `now` (the wait for the next one then starts)."""
        if now < self._next:
            return False
        self._next = now + self._wait
        self._wait = min(2 * self._wait, self._most)
        return True
