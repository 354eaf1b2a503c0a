"""Why a received packet is dropped: one exception, with a short cause for the drop counters."""
from __future__ import annotations


class PacketError(ValueError):
    """A packet that is malformed, truncated, or not for us. `cause` is a short stable name for the
    drop counters and --json ("short", "bad_identifier", "bad_vector", "bad_length", ...); the
    message says what exactly was wrong."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause
