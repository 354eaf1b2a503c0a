"""Open Pixel Control (OPC) over TCP (port 7890), decoded incrementally.

Byte layout, from the specification at http://openpixelcontrol.org/ ("Specification"):

    "Each message has a 4-byte header followed by a variable-length data block":
    byte 0      channel, 0 to 255 (0 = broadcast to all strands, 1-255 one strand each)
    byte 1      command, 0 to 255
    bytes 2-3   length n of the data block, "an unsigned two-byte number with the high byte
                first", 0 to 65535
    n bytes     data

    command 0   set 8-bit pixel colours: R G B for pixel 0, then pixel 1, ...
    command 255 system exclusive: the first two data bytes are a system ID

Every message is returned, whatever its command (the bridge uses command 0, ignores system
exclusive and decides about the others). A message is at most 4 + 65535 bytes, so the decoder
never holds more than that: it keeps only the unfinished message at the end of what it was fed.
A stream cannot be malformed at this level (any 4 bytes are a valid header), so the decoder never
raises; a connection closed mid-message leaves `pending` bytes the caller may count.
"""
from __future__ import annotations

from dataclasses import dataclass

PORT = 7890
HEADER_LEN = 4
MAX_DATA = 65535
MAX_BUFFER = HEADER_LEN + MAX_DATA

CMD_SET_PIXELS = 0
CMD_SYSEX = 255


@dataclass(frozen=True)
class OpcMessage:
    channel: int
    command: int
    data: bytes

    @property
    def is_set_pixels(self) -> bool:
        return self.command == CMD_SET_PIXELS

    @property
    def is_sysex(self) -> bool:
        return self.command == CMD_SYSEX


class OpcDecoder:
    """Feed it the bytes of one TCP connection as they arrive; it returns the whole messages."""

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.messages = 0  # messages decoded so far

    @property
    def pending(self) -> int:
        """Bytes of an unfinished message held (at most MAX_BUFFER - 1)."""
        return len(self._buffer)

    def feed(self, chunk: bytes) -> list[OpcMessage]:
        out: list[OpcMessage] = []
        view = memoryview(bytes(chunk))
        while view:
            buf = self._buffer
            if len(buf) < HEADER_LEN:
                take = HEADER_LEN - len(buf)
                buf += view[:take]
                view = view[take:]
                if len(buf) < HEADER_LEN:
                    break
            need = HEADER_LEN + ((buf[2] << 8) | buf[3])
            take = need - len(buf)
            buf += view[:take]
            view = view[take:]
            if len(buf) < need:
                break
            out.append(OpcMessage(channel=buf[0], command=buf[1], data=bytes(buf[HEADER_LEN:])))
            self._buffer = bytearray()
        self.messages += len(out)
        return out

    def reset(self) -> int:
        """Forget an unfinished message (the connection closed); returns the bytes dropped."""
        dropped = len(self._buffer)
        self._buffer = bytearray()
        return dropped
