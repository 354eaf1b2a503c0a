"""One frozen dataclass per message, field names exactly as in the spec's MESSAGES table.

Fixed fields are packed little-endian without padding; a message may end in a tail that runs to
the end of the payload: `data: bytes` (PING, PONG, FRAME_DATA) or `values: tuple[int, ...]` of
little-endian u16 (SET_LUT). Field values are range-checked when a message is made, so a message
that exists can always be encoded.

    encode(msg) -> payload bytes       decode(type, payload) -> message
    wire(msg, seq) -> wire bytes       decode_packet(packet) -> message
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from typing import ClassVar, Union

from .constants import ErrorCode, MsgType
from .errors import ProtocolError
from .framing import Packet, encode_packet

_MAX = {"B": 0xFF, "H": 0xFFFF, "I": 0xFFFFFFFF}
_BY_TYPE: dict[int, type] = {}


def _message(msg_type: MsgType, layout: str, tail: str | None = None):
    """Register a message class: its type, the struct codes of its fixed fields, its tail."""

    def register(cls):
        names = [f.name for f in fields(cls)]
        fixed = names[:-1] if tail else names
        assert len(fixed) == len(layout), cls
        assert tail is None or names[-1] == {"bytes": "data", "u16[]": "values"}[tail], cls
        cls.TYPE = msg_type
        cls._STRUCT = struct.Struct("<" + layout)
        cls._FIXED = tuple(zip(fixed, layout))
        cls._TAIL = tail
        _BY_TYPE[msg_type] = cls
        return cls

    return register


class _Base:
    TYPE: ClassVar[MsgType]
    _STRUCT: ClassVar[struct.Struct]
    _FIXED: ClassVar[tuple[tuple[str, str], ...]]
    _TAIL: ClassVar[str | None]

    def __post_init__(self) -> None:
        for name, code in self._FIXED:
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 <= value <= _MAX[code]:
                raise ProtocolError(ErrorCode.BAD_VALUE,
                                    f"{self.TYPE.name}.{name} = {value!r} is not a u{_bits(code)}")
        if self._TAIL == "bytes":
            if not isinstance(self.data, (bytes, bytearray, memoryview)):
                raise ProtocolError(ErrorCode.BAD_VALUE, f"{self.TYPE.name}.data must be bytes")
            if type(self.data) is not bytes:
                object.__setattr__(self, "data", bytes(self.data))
        elif self._TAIL == "u16[]":
            values = tuple(self.values)
            if not all(isinstance(v, int) and 0 <= v <= 0xFFFF for v in values):
                raise ProtocolError(ErrorCode.BAD_VALUE, f"{self.TYPE.name}.values must all be u16")
            object.__setattr__(self, "values", values)


def _bits(code: str) -> int:
    return struct.calcsize(code) * 8


# host -> device

@_message(MsgType.HELLO, "B")
@dataclass(frozen=True)
class Hello(_Base):
    host_version: int


@_message(MsgType.PING, "", "bytes")
@dataclass(frozen=True)
class Ping(_Base):
    data: bytes = b""


@_message(MsgType.GET_STATS, "")
@dataclass(frozen=True)
class GetStats(_Base):
    pass


@_message(MsgType.FRAME_DATA, "HBI", "bytes")
@dataclass(frozen=True)
class FrameData(_Base):
    frame_id: int
    format: int
    offset: int
    data: bytes


@_message(MsgType.PRESENT, "HII")
@dataclass(frozen=True)
class Present(_Base):
    frame_id: int
    cells: int
    frame_crc: int


@_message(MsgType.SET_BRIGHTNESS, "B")
@dataclass(frozen=True)
class SetBrightness(_Base):
    brightness: int


@_message(MsgType.SET_LUT, "BB", "u16[]")
@dataclass(frozen=True)
class SetLut(_Base):
    channel: int
    first: int
    values: tuple[int, ...] = ()


@_message(MsgType.SET_POWER_LIMIT, "I")
@dataclass(frozen=True)
class SetPowerLimit(_Base):
    budget_ma: int


@_message(MsgType.SET_BLANK_TIMEOUT, "I")
@dataclass(frozen=True)
class SetBlankTimeout(_Base):
    timeout_ms: int


@_message(MsgType.SET_SCAN, "BBHH")
@dataclass(frozen=True)
class SetScan(_Base):
    bit_depth: int
    dither: int
    lsb_ns: int
    blank_ns: int


@_message(MsgType.TEST_PATTERN, "BBBBHI")
@dataclass(frozen=True)
class TestPattern(_Base):
    __test__ = False  # not a pytest test class, despite the name

    pattern: int
    r: int
    g: int
    b: int
    period_ms: int
    cell: int


# device -> host

@_message(MsgType.INFO, "BBHIIIHHBBBB")
@dataclass(frozen=True)
class Info(_Base):
    protocol_version: int
    flags: int
    board_id: int
    firmware_version: int
    layout_id: int
    cells_per_module: int
    module_count: int
    max_payload: int
    frame_buffers: int
    pixel_formats: int
    max_bit_depth: int
    channels: int


@_message(MsgType.PONG, "", "bytes")
@dataclass(frozen=True)
class Pong(_Base):
    data: bytes = b""


@_message(MsgType.STATS, "IIIIIIIIIHIBBBB")
@dataclass(frozen=True)
class Stats(_Base):
    frames_received: int
    frames_shown: int
    frames_dropped: int
    crc_errors: int
    frame_crc_errors: int
    framing_errors: int
    naks_sent: int
    refresh_hz_x100: int
    uptime_ms: int
    shown_frame_id: int
    shown_frame_crc: int
    bit_depth: int
    brightness: int
    credits: int
    flags: int


@_message(MsgType.ACK, "HBBH")
@dataclass(frozen=True)
class Ack(_Base):
    acked_seq: int
    acked_type: int
    credits: int
    frame_id: int


@_message(MsgType.NAK, "HBBBH")
@dataclass(frozen=True)
class Nak(_Base):
    acked_seq: int
    acked_type: int
    error: int
    credits: int
    frame_id: int


@_message(MsgType.CREDIT, "HBHI")
@dataclass(frozen=True)
class Credit(_Base):
    last_seq: int
    credits: int
    shown_frame_id: int
    shown_frame_crc: int


Message = Union[Hello, Ping, GetStats, FrameData, Present, SetBrightness, SetLut, SetPowerLimit,
                SetBlankTimeout, SetScan, TestPattern, Info, Pong, Stats, Ack, Nak, Credit]
MESSAGE_CLASSES: dict[MsgType, type] = {MsgType(t): cls for t, cls in _BY_TYPE.items()}
assert set(MESSAGE_CLASSES) == set(MsgType)


def encode(msg: Message) -> bytes:
    """The payload bytes of a message."""
    head = msg._STRUCT.pack(*(getattr(msg, name) for name, _ in msg._FIXED))
    if msg._TAIL == "bytes":
        return head + msg.data
    if msg._TAIL == "u16[]":
        return head + struct.pack(f"<{len(msg.values)}H", *msg.values)
    return head


def decode(type_: int, payload: bytes) -> Message:
    """The message a payload of this type carries; ProtocolError UNKNOWN_TYPE or BAD_LENGTH if none."""
    cls = _BY_TYPE.get(type_)
    if cls is None:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"unknown message type 0x{type_:02x}")
    size = cls._STRUCT.size
    n = len(payload)
    name = cls.TYPE.name
    if cls._TAIL is None and n != size:
        raise ProtocolError(ErrorCode.BAD_LENGTH, f"{name} payload is {n} bytes, not {size}")
    if n < size:
        raise ProtocolError(ErrorCode.BAD_LENGTH, f"{name} payload is {n} bytes, less than {size}")
    head = cls._STRUCT.unpack_from(payload)
    if cls._TAIL == "bytes":
        return cls(*head, bytes(payload[size:]))
    if cls._TAIL == "u16[]":
        if (n - size) % 2:
            raise ProtocolError(ErrorCode.BAD_LENGTH,
                                f"{name} values are {n - size} bytes, not a whole number of u16")
        return cls(*head, struct.unpack_from(f"<{(n - size) // 2}H", payload, size))
    return cls(*head)


def decode_packet(packet: Packet) -> Message:
    """The message a decoded packet carries (its seq is the packet's, not part of the message)."""
    return decode(packet.type, packet.payload)


def wire(msg: Message, seq: int) -> bytes:
    """The wire bytes of a message sent with this sequence number."""
    return encode_packet(msg.TYPE, seq, encode(msg))
