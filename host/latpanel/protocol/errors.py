"""The protocol's one error type: a packet or message that breaks the wire format.

Deliberately not a latpanel.errors.UserError: a corrupted wire is nobody's bad input. The CLI layer
decides later how it maps to an exit status.
"""
from __future__ import annotations

from .constants import ErrorCode


class ProtocolError(Exception):
    """A wire-format violation, with the protocol's ErrorCode for it (the code a NAK would carry)."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = ErrorCode(code)
        self.message = message

    def __repr__(self) -> str:
        return f"ProtocolError({self.code.name}, {self.message!r})"
