"""Protocol numbers, written by hand; tests/test_protocol_vectors.py checks them against
protocol/vectors/constants.json (which protocol/vectors/generate.py writes from the spec)."""
from __future__ import annotations

from enum import IntEnum

PROTOCOL_VERSION = 1
HEADER_SIZE = 3  # type u8, seq u16 little-endian
CRC_SIZE = 4  # zlib.crc32 of header + payload, little-endian u32
MIN_PACKET = HEADER_SIZE + CRC_SIZE
DELIMITER = b"\x00"
# Message types kept free for firmware-update messages, inclusive ranges.
RESERVED_UPDATE_TYPES = {"host": (0x30, 0x3F), "device": (0xB0, 0xBF)}


class MsgType(IntEnum):
    HELLO = 0x01
    PING = 0x02
    GET_STATS = 0x03
    FRAME_DATA = 0x10
    PRESENT = 0x11
    SET_BRIGHTNESS = 0x20
    SET_LUT = 0x21
    SET_POWER_LIMIT = 0x22
    SET_BLANK_TIMEOUT = 0x23
    SET_SCAN = 0x24
    TEST_PATTERN = 0x25
    INFO = 0x81
    PONG = 0x82
    STATS = 0x83
    ACK = 0x90
    NAK = 0x91
    CREDIT = 0x92


class ErrorCode(IntEnum):
    BAD_CRC = 1
    FRAMING = 2
    OVERSIZE = 3
    SHORT = 4
    UNKNOWN_TYPE = 5
    BAD_LENGTH = 6
    BAD_VALUE = 7
    UNSUPPORTED_FORMAT = 8
    BAD_OFFSET = 9
    NOT_READY = 10
    FRAME_INCOMPLETE = 11
    FRAME_CRC = 12
    BAD_VERSION = 13


class PixelFormat(IntEnum):
    RGB888 = 1
    RGB565 = 2


class Pattern(IntEnum):
    OFF = 0
    SOLID = 1
    WALK = 2
    SCAN_LINES = 3
    MODULES = 4
    INDEX_GRADIENT = 5
