"""Packets on the byte stream: header + payload + CRC-32, COBS-encoded, each ended by one 0x00.

encode_packet() makes the wire bytes of one packet. StreamDecoder turns a byte stream, fed in
chunks of any size, into Packet and FrameError events by the spec's decoder rules; it splits on
delimiters with bytes operations and decodes each frame with the cobs C extension, so the Python
work is per frame, never per byte.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from cobs import cobs

from .constants import CRC_SIZE, DELIMITER, HEADER_SIZE, MIN_PACKET, ErrorCode
from .errors import ProtocolError

_HEADER = struct.Struct("<BH")


@dataclass(frozen=True, slots=True)
class Packet:
    """A frame that decoded and passed its CRC. type is a plain int: it may be one we don't know."""

    type: int
    seq: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class FrameError:
    """A frame the decoder dropped, and why (BAD_CRC, FRAMING, OVERSIZE or SHORT)."""

    code: ErrorCode


Event = Packet | FrameError


def max_encoded(max_packet: int) -> int:
    """The longest COBS encoding of a max_packet-byte packet, without its delimiter."""
    return max_packet + 1 + max_packet // 254


def packet_bytes(type_: int, seq: int, payload: bytes) -> bytes:
    """The decoded packet: header, payload, CRC-32 (little-endian) of header + payload."""
    if not 0 <= type_ <= 0xFF:
        raise ProtocolError(ErrorCode.BAD_VALUE, f"packet type {type_} is not a u8")
    if not 0 <= seq <= 0xFFFF:
        raise ProtocolError(ErrorCode.BAD_VALUE, f"sequence number {seq} is not a u16")
    body = _HEADER.pack(type_, seq) + bytes(payload)
    return body + zlib.crc32(body).to_bytes(CRC_SIZE, "little")


def encode_packet(type_: int, seq: int, payload: bytes) -> bytes:
    """The wire bytes of one packet: COBS(header + payload + CRC-32) followed by the 0x00 delimiter."""
    return cobs.encode(packet_bytes(type_, seq, payload)) + DELIMITER


class StreamDecoder:
    """Byte stream -> events, by the spec's rules, checked at each delimiter in this order:

    encoded length > max_encoded(max_packet) -> OVERSIZE; invalid COBS -> FRAMING;
    decoded length > max_packet -> OVERSIZE; decoded length < 7 -> SHORT; CRC mismatch -> BAD_CRC;
    otherwise a Packet. Empty frames (repeated delimiters) yield nothing. Bytes after the last
    delimiter stay pending; once the pending frame is longer than the encoded bound only its length
    is kept, and it is reported as one OVERSIZE at its delimiter.
    """

    def __init__(self, max_payload: int) -> None:
        if max_payload < 0:
            raise ValueError(f"max_payload must be >= 0, not {max_payload}")
        self.max_payload = max_payload
        self.max_packet = max_payload + MIN_PACKET
        self.max_encoded = max_encoded(self.max_packet)
        self._pending = bytearray()
        self._overflow = False
        self._pending_len = 0  # bytes of the pending frame, also once they are no longer kept

    @property
    def pending(self) -> int:
        """How many bytes of an unfinished frame have been fed (kept or, if oversize, counted)."""
        return self._pending_len

    def discard(self) -> None:
        """Forget the unfinished frame, reporting nothing (the caller decides what to report)."""
        self._pending = bytearray()
        self._overflow = False
        self._pending_len = 0

    def feed(self, data: bytes) -> list[Event]:
        """Events of every frame that `data` completes, in stream order."""
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(data)
        parts = data.split(DELIMITER)
        if len(parts) == 1:
            self._hold(data)
            return []
        events: list[Event] = []
        first = parts[0]
        if self._pending_len:
            self._hold(first)
            if self._overflow:
                events.append(FrameError(ErrorCode.OVERSIZE))
            else:
                events.append(self._frame(bytes(self._pending)))
            self.discard()
        elif first:
            events.append(self._frame(first))
        frame = self._frame
        events.extend(frame(f) for f in parts[1:-1] if f)
        self._hold(parts[-1])
        return events

    def _hold(self, chunk: bytes) -> None:
        if not chunk:
            return
        self._pending_len += len(chunk)
        if self._overflow:
            return
        if self._pending_len > self.max_encoded:
            self._overflow = True
            self._pending = bytearray()
        else:
            self._pending += chunk

    def _frame(self, frame: bytes) -> Event:
        """The event of one complete, non-empty frame (delimiter removed)."""
        if len(frame) > self.max_encoded:
            return FrameError(ErrorCode.OVERSIZE)
        try:
            data = cobs.decode(frame)
        except cobs.DecodeError:
            return FrameError(ErrorCode.FRAMING)
        if len(data) > self.max_packet:
            return FrameError(ErrorCode.OVERSIZE)
        if len(data) < MIN_PACKET:
            return FrameError(ErrorCode.SHORT)
        body = memoryview(data)[:-CRC_SIZE]
        if zlib.crc32(body) != int.from_bytes(data[-CRC_SIZE:], "little"):
            return FrameError(ErrorCode.BAD_CRC)
        return Packet(data[0], data[1] | data[2] << 8, data[HEADER_SIZE:-CRC_SIZE])
