"""DDP (Distributed Display Protocol, 3waylabs), one UDP datagram (port 4048) decoded.

Byte layout, from the specification at http://www.3waylabs.com/ddp/ ("Packet Format"):

    byte 0      flags: V V x T S R Q P
                VV   protocol version, bits 7-6; version 1 is 01 (DDP_FLAGS1_VER1 = 0x40)
                x    reserved (bit 5)
                T    timecode field appended to the header (0x10)
                S    storage: data comes from storage, not the data field (0x08)
                R    reply to a query; always set by a Display (0x04)
                Q    query: requests `length` bytes from the ID at `offset`, no data sent (0x02)
                P    push: display what has been written (0x01)
    byte 1      x x x x n n n n: sequence number 1-15, 0 if not used (high 4 bits reserved)
    byte 2      data type: C R TTT SSS (C customer-defined, R reserved, TTT 001 = RGB,
                SSS 3 = 8 bits per element), "set to zero if not used or undefined"
    byte 3      source or destination ID (1 = default output device, 246 control,
                250 config, 251 status, 254 DMX transit, 255 all devices)
    bytes 4-7   data offset in bytes, 32-bit, MSB first
    bytes 8-9   data length in bytes, 16-bit, MSB first (for a query: the size to read, and
                no data field follows the header)
    bytes 10-13 timecode, only if T is set (not counted in the data length)
    byte 10/14  start of data

Data types accepted (RGB, 8 bits per channel): 0x0B (TTT = 001 RGB, SSS = 011 8-bit), 0x01 (what
the specification's own example code sends, `dh.type = 1`) and 0x00 (undefined; LX Studio's
DDPDatagram sends it for RGB data). Anything else is dropped with cause "data_type".
"""
from __future__ import annotations

from dataclasses import dataclass

from .errors import PacketError

PORT = 4048
HEADER_LEN = 10
HEADER_LEN_TIMECODE = 14

VERSION_MASK = 0xC0
FLAG_TIMECODE = 0x10
FLAG_STORAGE = 0x08
FLAG_REPLY = 0x04
FLAG_QUERY = 0x02
FLAG_PUSH = 0x01

TYPE_UNDEFINED = 0x00
TYPE_LEGACY_RGB = 0x01
TYPE_RGB8 = 0x0B  # C=0 R=0 TTT=001 (RGB) SSS=011 (8 bits)
ACCEPTED_TYPES = frozenset({TYPE_UNDEFINED, TYPE_LEGACY_RGB, TYPE_RGB8})

ID_DISPLAY = 1
ID_CONTROL = 246
ID_CONFIG = 250
ID_STATUS = 251
ID_DMX = 254
ID_ALL = 255


@dataclass(frozen=True)
class DdpPacket:
    version: int
    push: bool
    query: bool
    reply: bool
    storage: bool
    timecode: int | None  # the 32-bit timecode when the T flag is set, else None
    sequence: int  # 0 = not used, else 1-15
    data_type: int
    destination: int
    offset: int  # bytes
    length: int  # bytes (for a query: the number of bytes requested)
    data: bytes

    @property
    def has_timecode(self) -> bool:
        return self.timecode is not None


def parse(datagram: bytes) -> DdpPacket:
    """Decode one DDP datagram, or raise PacketError saying why it is dropped."""
    datagram = bytes(datagram)
    if len(datagram) < HEADER_LEN:
        raise PacketError("short", f"DDP header is {HEADER_LEN} bytes, got {len(datagram)}")
    flags = datagram[0]
    version = (flags & VERSION_MASK) >> 6
    if version != 1:
        raise PacketError("bad_version", f"DDP version {version}, only version 1 is understood")
    has_timecode = bool(flags & FLAG_TIMECODE)
    header_len = HEADER_LEN_TIMECODE if has_timecode else HEADER_LEN
    if len(datagram) < header_len:
        raise PacketError(
            "short", f"DDP header with timecode is {header_len} bytes, got {len(datagram)}"
        )
    data_type = datagram[2]
    if data_type not in ACCEPTED_TYPES:
        raise PacketError(
            "data_type", f"DDP data type 0x{data_type:02x} is not RGB with 8 bits per channel"
        )
    offset = int.from_bytes(datagram[4:8], "big")
    length = int.from_bytes(datagram[8:10], "big")
    timecode = int.from_bytes(datagram[10:14], "big") if has_timecode else None
    query = bool(flags & FLAG_QUERY)
    reply = bool(flags & FLAG_REPLY)
    body = datagram[header_len:]
    # "for Queries, [length] specifies size of data to read, no data field follows header";
    # "if Reply, Q flag is ignored", so a reply carries its data.
    expected = 0 if (query and not reply) else length
    if len(body) < expected:
        raise PacketError(
            "short", f"DDP length field says {expected} data bytes, the datagram has {len(body)}"
        )
    if len(body) > expected:
        raise PacketError(
            "bad_length",
            f"DDP length field says {expected} data bytes, the datagram has {len(body)}",
        )
    return DdpPacket(
        version=version,
        push=bool(flags & FLAG_PUSH),
        query=query,
        reply=reply,
        storage=bool(flags & FLAG_STORAGE),
        timecode=timecode,
        sequence=datagram[1] & 0x0F,
        data_type=data_type,
        destination=datagram[3],
        offset=offset,
        length=length,
        data=body,
    )
