"""TPM2 (serial) and TPM2.net (UDP port 65506) decoded.

Byte layouts, from the TPM2 and TPM2.net specifications (tpm2.de, "TPM2 Protokoll" /
"TPM2.net Protokoll", the German/English PDFs):

TPM2.net, one UDP datagram:
    byte 0      0x9C  block start
    byte 1      packet type: 0xDA data frame, 0xC0 command, 0xAA requested response
    bytes 2-3   frame size: the number of data bytes, high byte first
    byte 4      packet number (1-255): this packet's place when a frame is split
    byte 5      number of packets (1-255) the frame is split into
    n bytes     data
    last byte   0x36  block end

TPM2 serial, a byte stream (USB CDC, UART):
    byte 0      0xC9  block start
    byte 1      block type: 0xDA data frame, 0xC0 command, 0xAA requested response
    bytes 2-3   frame size, high byte first
    n bytes     data
    last byte   0x36  block end

A real implementation's serial bytes (coral/tpm2net, examples/demo.rs) are used in the tests:
C9 C0 00 05 80 00 20 40 FF 36, a command block with 5 data bytes.

The serial stream decoder never raises: it scans for 0xC9, takes a block when its type is known,
its size within `max_size` and its end byte 0x36, and otherwise drops the one start byte and scans
on (so a real block inside garbage is still found). Dropped bytes are counted in `dropped`.
It buffers at most 4 + max_size + 1 bytes.
"""
from __future__ import annotations

from dataclasses import dataclass

from .errors import PacketError

NET_PORT = 65506
NET_START = 0x9C
SERIAL_START = 0xC9
END = 0x36

TYPE_DATA = 0xDA
TYPE_COMMAND = 0xC0
TYPE_RESPONSE = 0xAA
TYPES = frozenset({TYPE_DATA, TYPE_COMMAND, TYPE_RESPONSE})

NET_HEADER_LEN = 6
SERIAL_HEADER_LEN = 4
MAX_SIZE = 0xFFFF


@dataclass(frozen=True)
class Tpm2NetPacket:
    packet_type: int
    packet_number: int
    packet_count: int
    data: bytes

    @property
    def is_data(self) -> bool:
        return self.packet_type == TYPE_DATA


@dataclass(frozen=True)
class Tpm2Block:
    block_type: int
    data: bytes

    @property
    def is_data(self) -> bool:
        return self.block_type == TYPE_DATA


def parse_net(datagram: bytes) -> Tpm2NetPacket:
    """Decode one TPM2.net datagram, or raise PacketError saying why it is dropped."""
    datagram = bytes(datagram)
    if len(datagram) < NET_HEADER_LEN + 1:
        raise PacketError(
            "short", f"TPM2.net needs {NET_HEADER_LEN} header bytes and an end byte, "
            f"got {len(datagram)} bytes"
        )
    if datagram[0] != NET_START:
        raise PacketError(
            "bad_identifier", f"TPM2.net starts with 0x9c, this starts with 0x{datagram[0]:02x}"
        )
    packet_type = datagram[1]
    if packet_type not in TYPES:
        raise PacketError("bad_type", f"TPM2.net packet type 0x{packet_type:02x} is unknown")
    size = (datagram[2] << 8) | datagram[3]
    need = NET_HEADER_LEN + size + 1
    if len(datagram) < need:
        raise PacketError(
            "short", f"TPM2.net frame size {size} needs {need} bytes, got {len(datagram)}"
        )
    if len(datagram) > need:
        raise PacketError(
            "bad_length", f"TPM2.net frame size {size} needs {need} bytes, got {len(datagram)}"
        )
    if datagram[-1] != END:
        raise PacketError(
            "bad_end", f"TPM2.net ends with 0x36, this ends with 0x{datagram[-1]:02x}"
        )
    return Tpm2NetPacket(
        packet_type=packet_type,
        packet_number=datagram[4],
        packet_count=datagram[5],
        data=datagram[NET_HEADER_LEN : NET_HEADER_LEN + size],
    )


class Tpm2SerialDecoder:
    """Feed it a serial port's bytes as they arrive; it returns the whole blocks found."""

    def __init__(self, max_size: int = MAX_SIZE) -> None:
        if not 0 <= max_size <= MAX_SIZE:
            raise ValueError(f"max_size must be 0..{MAX_SIZE}")
        self.max_size = max_size
        self._buffer = bytearray()
        self.dropped = 0  # bytes skipped as garbage
        self.bad_blocks = 0  # start bytes whose block was rejected (type, size or end byte)
        self.blocks = 0

    @property
    def max_buffer(self) -> int:
        return SERIAL_HEADER_LEN + self.max_size + 1

    @property
    def pending(self) -> int:
        return len(self._buffer)

    def feed(self, chunk: bytes) -> list[Tpm2Block]:
        buf = self._buffer
        out: list[Tpm2Block] = []
        pos = 0
        data = bytes(chunk)
        while pos < len(data) or buf:
            # Take only as much as the next decision can need, so the buffer stays bounded.
            room = self.max_buffer - len(buf)
            if room > 0 and pos < len(data):
                buf += data[pos : pos + room]
                pos += min(room, len(data) - pos)
            start = buf.find(SERIAL_START)
            if start < 0:
                self.dropped += len(buf)
                buf.clear()
                continue
            if start:
                self.dropped += start
                del buf[:start]
            if len(buf) < SERIAL_HEADER_LEN:
                if pos >= len(data):
                    break
                continue
            size = (buf[2] << 8) | buf[3]
            if buf[1] not in TYPES or size > self.max_size:
                self._reject(buf)
                continue
            need = SERIAL_HEADER_LEN + size + 1
            if len(buf) < need:
                if pos >= len(data):
                    break
                continue
            if buf[need - 1] != END:
                self._reject(buf)
                continue
            out.append(Tpm2Block(block_type=buf[1], data=bytes(buf[SERIAL_HEADER_LEN : need - 1])))
            del buf[:need]
        self.blocks += len(out)
        return out

    def _reject(self, buf: bytearray) -> None:
        self.bad_blocks += 1
        self.dropped += 1
        del buf[:1]
