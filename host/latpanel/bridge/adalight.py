"""Adalight, the serial protocol of Adafruit's Adalight/LEDstream, decoded incrementally.

Byte layout, as Adafruit's LEDstream sketch reads it and Hyperion's LedDeviceAdalight and
Prismatik (Lightpack) write it:

    bytes 0-2   "Ada" (0x41 0x64 0x61), the magic word
    byte 3      LED count high byte  } count = number of LEDs - 1
    byte 4      LED count low byte   }
    byte 5      checksum = high ^ low ^ 0x55
    then        (count + 1) * 3 bytes: R G B for each LED

Hyperion (libsrc/leddevice LedDeviceAdalight::write) fills `_ledBuffer[0..2] = 'A','d','a'`,
`_ledBuffer[3] = ((ledValues.size() - 1) >> 8) & 0xFF` (the count high byte) and the low byte
after it; the Arduino receivers (FastLED Adalight sketches) check
`checksum != (highByte ^ lowByte ^ 0x55)` and take `ledCount = (highByte << 8 | lowByte) + 1`.

There is no end marker, so once a header's checksum matches, the next (count + 1) * 3 bytes are
the frame whatever they are. A header whose checksum does not match, or that announces more than
`max_leds` LEDs, is counted in `bad_headers` and only its first byte ("A") is dropped, so the
scan for the magic word restarts at the next byte. Bytes skipped are counted in `dropped`.
The decoder never raises and buffers at most 6 + max_leds * 3 bytes.
"""
from __future__ import annotations

from dataclasses import dataclass

MAGIC = b"Ada"
HEADER_LEN = 6
MAX_LEDS = 0x10000  # count field 0xFFFF + 1


@dataclass(frozen=True)
class AdalightFrame:
    leds: int  # count field + 1
    data: bytes  # leds * 3 bytes, R G B per LED


class AdalightDecoder:
    def __init__(self, max_leds: int = MAX_LEDS) -> None:
        if not 1 <= max_leds <= MAX_LEDS:
            raise ValueError(f"max_leds must be 1..{MAX_LEDS}")
        self.max_leds = max_leds
        self._buffer = bytearray()
        self.dropped = 0  # bytes skipped: garbage, and the first byte of each bad header
        self.bad_headers = 0  # "Ada" headers rejected (checksum, or more than max_leds)
        self.frames = 0

    @property
    def max_buffer(self) -> int:
        return HEADER_LEN + self.max_leds * 3

    @property
    def pending(self) -> int:
        return len(self._buffer)

    def feed(self, chunk: bytes) -> list[AdalightFrame]:
        buf = self._buffer
        out: list[AdalightFrame] = []
        data = bytes(chunk)
        pos = 0
        while pos < len(data) or buf:
            room = self.max_buffer - len(buf)
            if room > 0 and pos < len(data):
                buf += data[pos : pos + room]
                pos += min(room, len(data) - pos)
            exhausted = pos >= len(data)
            start = buf.find(MAGIC)
            if start < 0:
                # Keep a tail that may be the start of the magic word ("A" or "Ad").
                keep = 0
                if buf.endswith(b"Ad"):
                    keep = 2
                elif buf.endswith(b"A"):
                    keep = 1
                self.dropped += len(buf) - keep
                del buf[: len(buf) - keep]
                if exhausted:
                    break
                continue
            if start:
                self.dropped += start
                del buf[:start]
            if len(buf) < HEADER_LEN:
                if exhausted:
                    break
                continue
            hi, lo, check = buf[3], buf[4], buf[5]
            leds = ((hi << 8) | lo) + 1
            if check != hi ^ lo ^ 0x55 or leds > self.max_leds:
                self.bad_headers += 1
                self.dropped += 1
                del buf[:1]
                continue
            need = HEADER_LEN + leds * 3
            if len(buf) < need:
                if exhausted:
                    break
                continue
            out.append(AdalightFrame(leds=leds, data=bytes(buf[HEADER_LEN:need])))
            del buf[:need]
        self.frames += len(out)
        return out
