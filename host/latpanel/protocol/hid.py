"""The byte stream over USB HID: 64-byte reports of [count, count stream bytes, zero padding].

count is 0..63. A report whose count is above 63 is a framing error: the receiver discards its
partial frame as if a delimiter had come, and reports one FRAMING; the report's bytes are ignored.
"""
from __future__ import annotations

from .constants import ErrorCode
from .errors import ProtocolError
from .framing import Event, FrameError, StreamDecoder

REPORT_SIZE = 64
REPORT_DATA = REPORT_SIZE - 1


def to_reports(stream: bytes) -> list[bytes]:
    """The reports that carry a stream, every one full but the last; no report for no bytes."""
    return [(bytes([len(chunk)]) + chunk).ljust(REPORT_SIZE, b"\x00")
            for chunk in (stream[k:k + REPORT_DATA] for k in range(0, len(stream), REPORT_DATA))]


def report_bytes(report: bytes) -> bytes | None:
    """The stream bytes a report carries, or None if its count is invalid (above 63)."""
    if len(report) != REPORT_SIZE:
        raise ProtocolError(ErrorCode.BAD_LENGTH, f"a HID report is {REPORT_SIZE} bytes, not {len(report)}")
    count = report[0]
    if count > REPORT_DATA:
        return None
    return bytes(report[1:1 + count])


class HidDecoder:
    """Reports -> the same events a StreamDecoder gives for the bytes they carry."""

    def __init__(self, max_payload: int) -> None:
        self.stream = StreamDecoder(max_payload)

    def feed_report(self, report: bytes) -> list[Event]:
        data = report_bytes(report)
        if data is None:
            self.stream.discard()
            return [FrameError(ErrorCode.FRAMING)]
        return self.stream.feed(data)

    def feed_reports(self, reports) -> list[Event]:
        events: list[Event] = []
        for report in reports:
            events += self.feed_report(report)
        return events
