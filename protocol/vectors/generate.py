#!/usr/bin/env python3
"""Writes protocol/vectors/*.json from the byte tables of protocol/SPEC.md.

This is the spec as code, kept deliberately independent of both codecs: its own COBS, its own
struct layouts, only the standard library (zlib for CRC-32). The host codec (Python) and the
firmware codec (C) are each tested against the JSON it writes; a test checks that the committed
JSON is exactly what this script produces, so the vectors cannot drift from it.

    python3 protocol/vectors/generate.py          # rewrite the JSON files
    python3 protocol/vectors/generate.py --check  # exit 1 if they differ
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib
from pathlib import Path

PROTOCOL_VERSION = 1
PROTOCOL_MINOR = 1
HERE = Path(__file__).resolve().parent
HEADER = "<BH"  # type, seq
MIN_PACKET = 3 + 4  # header + CRC-32

# name: (type, direction, [(field, struct code)], trailing variable part or None)
# Trailing parts: "bytes" (raw bytes to the end), "u16[]" (little-endian uint16 to the end),
# "sectors[]" (SLOT: entries of offset u32, size u32, crc u32 to the end).
MESSAGES = {
    "HELLO": (0x01, "host", [("host_version", "B")], None),
    "PING": (0x02, "host", [], "bytes"),
    "GET_STATS": (0x03, "host", [], None),
    "FRAME_DATA": (0x10, "host", [("frame_id", "H"), ("format", "B"), ("offset", "I")], "bytes"),
    "PRESENT": (0x11, "host", [("frame_id", "H"), ("cells", "I"), ("frame_crc", "I")], None),
    "SET_BRIGHTNESS": (0x20, "host", [("brightness", "B")], None),
    "SET_LUT": (0x21, "host", [("channel", "B"), ("first", "B")], "u16[]"),
    "SET_POWER_LIMIT": (0x22, "host", [("budget_ma", "I")], None),
    "SET_BLANK_TIMEOUT": (0x23, "host", [("timeout_ms", "I")], None),
    "SET_SCAN": (0x24, "host", [("bit_depth", "B"), ("dither", "B"), ("lsb_ns", "H"), ("blank_ns", "H")], None),
    "TEST_PATTERN": (0x25, "host", [("pattern", "B"), ("r", "B"), ("g", "B"), ("b", "B"),
                                    ("period_ms", "H"), ("cell", "I")], None),
    "ENTER_BOOTLOADER": (0x30, "host", [("key", "I")], None),
    "GET_SLOT": (0x31, "host", [("first", "H")], None),
    "UPDATE_BEGIN": (0x32, "host", [], "bytes"),  # exactly the 36-byte .lpfw header
    "FLASH_ERASE": (0x33, "host", [("offset", "I")], None),
    "FLASH_WRITE": (0x34, "host", [("offset", "I"), ("data_crc", "I")], "bytes"),
    "UPDATE_VERIFY": (0x35, "host", [], None),
    "BOOT": (0x36, "host", [], None),
    "RESET": (0x37, "host", [], None),
    "INFO": (0x81, "device", [("protocol_version", "B"), ("flags", "B"), ("board_id", "H"),
                              ("firmware_version", "I"), ("layout_id", "I"), ("cells_per_module", "I"),
                              ("module_count", "H"), ("max_payload", "H"), ("frame_buffers", "B"),
                              ("pixel_formats", "B"), ("max_bit_depth", "B"), ("channels", "B"),
                              ("protocol_minor", "B"), ("acked_seq", "H"), ("credits", "B")], None),
    "PONG": (0x82, "device", [], "bytes"),
    "STATS": (0x83, "device", [("frames_received", "I"), ("frames_shown", "I"), ("frames_dropped", "I"),
                               ("crc_errors", "I"), ("frame_crc_errors", "I"), ("framing_errors", "I"),
                               ("naks_sent", "I"), ("refresh_hz_x100", "I"), ("uptime_ms", "I"),
                               ("shown_frame_id", "H"), ("shown_frame_crc", "I"), ("bit_depth", "B"),
                               ("brightness", "B"), ("credits", "B"), ("flags", "B"),
                               ("acked_seq", "H"), ("lsb_ns", "H"), ("blank_ns", "H")], None),
    "ACK": (0x90, "device", [("acked_seq", "H"), ("acked_type", "B"), ("credits", "B"), ("frame_id", "H")], None),
    "NAK": (0x91, "device", [("acked_seq", "H"), ("acked_type", "B"), ("error", "B"), ("credits", "B"),
                             ("frame_id", "H")], None),
    "CREDIT": (0x92, "device", [("last_seq", "H"), ("credits", "B"), ("shown_frame_id", "H"),
                                ("shown_frame_crc", "I")], None),
    "SLOT": (0xB1, "device", [("acked_seq", "H"), ("slot_size", "I"), ("image_state", "B"),
                              ("image_version", "I"), ("image_layout_id", "I"), ("sector_count", "H"),
                              ("first", "H")], "sectors[]"),
}
# Fields of version 1.0, by message: the fields after them were added in 1.1 (SPEC.md marks them
# "(1.1)"). A fixed payload shorter than its 1.0 fields is BAD_LENGTH; see payload_fields().
V1_0_FIELDS = {"INFO": 12, "STATS": 15}
ERRORS = {"BAD_CRC": 1, "FRAMING": 2, "OVERSIZE": 3, "SHORT": 4, "UNKNOWN_TYPE": 5, "BAD_LENGTH": 6,
          "BAD_VALUE": 7, "UNSUPPORTED_FORMAT": 8, "BAD_OFFSET": 9, "NOT_READY": 10,
          "FRAME_INCOMPLETE": 11, "FRAME_CRC": 12, "BAD_VERSION": 13, "WRONG_BOARD": 14, "TOO_LARGE": 15,
          "NO_UPDATE": 16, "FLASH_ERROR": 17, "VERIFY_FAILED": 18, "NO_IMAGE": 19, "WRONG_MODE": 20,
          "CHUNK_CRC": 21}
PIXEL_FORMATS = {"RGB888": 1, "RGB565": 2}
# INFO board_id (SPEC section 2, INFO; section 8's table): which firmware port answers.
BOARDS = {"HOST": 1, "STM32F4": 2}
# Firmware update (SPEC section 8)
UPDATE = {"enter_bootloader_key": 0x544F4F42, "image_header_size": 36, "slot_sectors_per_reply": 83,
          "image_state": {"NONE": 0, "VALID": 1, "INVALID": 2},
          "info_flags": {"BOOTLOADER_PRESENT": 1, "IN_BOOTLOADER": 2}, "flash_write_overhead": 8}
PATTERNS = {"OFF": 0, "SOLID": 1, "WALK": 2, "SCAN_LINES": 3, "MODULES": 4, "INDEX_GRADIENT": 5}


def cobs_encode(data: bytes) -> bytes:
    out, block = bytearray(), bytearray()
    for byte in data:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def max_encoded(max_packet: int) -> int:
    """The longest COBS encoding of a max_packet-byte packet (without its delimiter)."""
    return max_packet + 1 + max_packet // 254


def cobs_decode(frame: bytes) -> bytes | None:
    """None when a block runs past the end of the frame."""
    out, k = bytearray(), 0
    while k < len(frame):
        code = frame[k]
        if k + code > len(frame):
            return None
        out += frame[k + 1:k + code]
        k += code
        if code != 0xFF and k < len(frame):
            out.append(0)
    return bytes(out)


def reference_decode(stream: bytes, max_payload: int) -> list[dict]:
    """SPEC.md's decoder rules, applied frame by frame, to confirm the hand-written expectations."""
    max_packet = max_payload + MIN_PACKET
    events = []
    for frame in stream.split(b"\x00")[:-1]:  # the part after the last delimiter is still pending
        if not frame:
            continue
        if len(frame) > max_encoded(max_packet):
            events.append({"error": "OVERSIZE"})
            continue
        data = cobs_decode(frame)
        if data is None:
            events.append({"error": "FRAMING"})
        elif len(data) > max_packet:
            events.append({"error": "OVERSIZE"})
        elif len(data) < MIN_PACKET:
            events.append({"error": "SHORT"})
        elif struct.unpack("<I", data[-4:])[0] != zlib.crc32(data[:-4]):
            events.append({"error": "BAD_CRC"})
        else:
            type_, seq = struct.unpack(HEADER, data[:3])
            events.append({"packet": {"type": type_, "seq": seq, "payload": data[3:-4].hex()}})
    return events


def packet(type_: int, seq: int, payload: bytes) -> bytes:
    """The decoded packet: header, payload, CRC-32 (little-endian) of header + payload."""
    body = struct.pack(HEADER, type_, seq) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def wire(type_: int, seq: int, payload: bytes) -> bytes:
    return cobs_encode(packet(type_, seq, payload)) + b"\x00"


def payload_of(name: str, fields: dict) -> bytes:
    _, _, layout, tail = MESSAGES[name]
    out = struct.pack("<" + "".join(code for _, code in layout), *(fields[f] for f, _ in layout))
    if tail == "bytes":
        out += bytes.fromhex(fields["data"])
    elif tail == "u16[]":
        out += struct.pack(f"<{len(fields['values'])}H", *fields["values"])
    elif tail == "sectors[]":
        for sector in fields["sectors"]:
            out += struct.pack("<III", sector["offset"], sector["size"], sector["crc"])
    return out


def lpfw_header(board_id: int, layout_id: int, version: int, payload: bytes, load_address: int) -> bytes:
    """The 36-byte .lpfw header (FIRMWARE_IMAGE.md), written here independently of the host code."""
    head = struct.pack("<4sHHHHIIIII", b"LPFW", 1, 36, board_id, 0, layout_id, version, len(payload),
                       zlib.crc32(payload), load_address)
    return head + struct.pack("<I", zlib.crc32(head))


def message_vectors() -> list[dict]:
    frame = bytes(range(1, 13))  # 4 RGB888 cells
    chunk = bytes((i * 37) & 0xFF for i in range(64))  # a FLASH_WRITE chunk with zeros in it
    cases = [
        ("HELLO", 0, {"host_version": 1}),
        ("PING", 1, {"data": "0000deadbeef00"}),
        ("PING", 2, {"data": ""}),
        ("GET_STATS", 3, {}),
        ("FRAME_DATA", 4, {"frame_id": 7, "format": 1, "offset": 0, "data": frame.hex()}),
        ("FRAME_DATA", 5, {"frame_id": 7, "format": 2, "offset": 1020, "data": "1f00e007"}),
        ("PRESENT", 6, {"frame_id": 7, "cells": 1024, "frame_crc": zlib.crc32(frame)}),
        ("SET_BRIGHTNESS", 7, {"brightness": 128}),
        ("SET_LUT", 8, {"channel": 1, "first": 254, "values": [4000, 4095]}),
        ("SET_LUT", 9, {"channel": 255, "first": 0, "values": []}),
        ("SET_POWER_LIMIT", 10, {"budget_ma": 4000}),
        ("SET_BLANK_TIMEOUT", 11, {"timeout_ms": 2500}),
        ("SET_SCAN", 12, {"bit_depth": 10, "dither": 1, "lsb_ns": 200, "blank_ns": 500}),
        ("TEST_PATTERN", 13, {"pattern": PATTERNS["WALK"], "r": 255, "g": 255, "b": 255,
                              "period_ms": 250, "cell": 0}),
        ("INFO", 0, {"protocol_version": 1, "flags": 1, "board_id": 1, "firmware_version": 0x000100,
                     "layout_id": 0x0E9EF8AC, "cells_per_module": 256, "module_count": 4,
                     "max_payload": 1024, "frame_buffers": 3, "pixel_formats": 3, "max_bit_depth": 12,
                     "channels": 3, "protocol_minor": 1, "acked_seq": 0, "credits": 2}),
        ("PONG", 1, {"data": "0000deadbeef00"}),
        ("STATS", 2, {"frames_received": 1000, "frames_shown": 990, "frames_dropped": 10, "crc_errors": 2,
                      "frame_crc_errors": 1, "framing_errors": 3, "naks_sent": 6, "refresh_hz_x100": 120000,
                      "uptime_ms": 65536000, "shown_frame_id": 65535, "shown_frame_crc": 0xCBF43926,
                      "bit_depth": 8, "brightness": 255, "credits": 2, "flags": 0, "acked_seq": 3,
                      "lsb_ns": 200, "blank_ns": 500}),
        ("ACK", 3, {"acked_seq": 6, "acked_type": 0x11, "credits": 2, "frame_id": 7}),
        ("NAK", 4, {"acked_seq": 5, "acked_type": 0x10, "error": ERRORS["BAD_OFFSET"], "credits": 3,
                    "frame_id": 7}),
        ("NAK", 5, {"acked_seq": 0, "acked_type": 0, "error": ERRORS["BAD_CRC"], "credits": 3,
                    "frame_id": 0xFFFF}),
        ("CREDIT", 6, {"last_seq": 6, "credits": 3, "shown_frame_id": 7, "shown_frame_crc": zlib.crc32(frame)}),
        ("ENTER_BOOTLOADER", 20, {"key": UPDATE["enter_bootloader_key"]}),
        ("GET_SLOT", 21, {"first": 0}),
        ("UPDATE_BEGIN", 22, {"data": lpfw_header(2, 0x0E9EF8AC, 0x000200, chunk, 0x0800C000).hex()}),
        ("FLASH_ERASE", 23, {"offset": 0x4000}),
        ("FLASH_WRITE", 24, {"offset": 0x4000, "data_crc": zlib.crc32(chunk), "data": chunk.hex()}),
        ("UPDATE_VERIFY", 25, {}),
        ("BOOT", 26, {}),
        ("RESET", 27, {}),
        ("INFO", 7, {"protocol_version": 1, "flags": 3, "board_id": 2, "firmware_version": 0x000100,
                     "layout_id": 0, "cells_per_module": 0, "module_count": 0, "max_payload": 1032,
                     "frame_buffers": 4, "pixel_formats": 0, "max_bit_depth": 0, "channels": 0,
                     "protocol_minor": 1, "acked_seq": 0xFFFE, "credits": 4}),
        ("SLOT", 8, {"acked_seq": 21, "slot_size": 0xF8000, "image_state": 1, "image_version": 0x000100,
                     "image_layout_id": 0x0E9EF8AC, "sector_count": 10, "first": 0,
                     "sectors": [{"offset": 0, "size": 0x4000, "crc": 0xAB54D286},
                                 {"offset": 0x4000, "size": 0x4000, "crc": 0x12345678}]}),
        ("SLOT", 9, {"acked_seq": 22, "slot_size": 0xF8000, "image_state": 0, "image_version": 0,
                     "image_layout_id": 0, "sector_count": 10, "first": 10, "sectors": []}),
        ("NAK", 10, {"acked_seq": 22, "acked_type": 0x32, "error": ERRORS["WRONG_BOARD"], "credits": 0,
                     "frame_id": 0xFFFF}),
        # sequence numbers wrap at 65536; payload bytes 0x00 and runs of 254+ non-zero bytes
        ("PING", 0xFFFF, {"data": "00" * 3 + "ab" * 300}),
    ]
    out = []
    for name, seq, fields in cases:
        type_, direction, _, _ = MESSAGES[name]
        payload = payload_of(name, fields)
        out.append({"name": name, "type": type_, "direction": direction, "seq": seq, "fields": fields,
                    "payload": payload.hex(), "packet": packet(type_, seq, payload).hex(),
                    "wire": wire(type_, seq, payload).hex()})
    return out


def payload_fields(name: str, payload: bytes) -> dict:
    """SPEC.md's payload length rules (Conventions): {"fields": ..., "absent": [...]} or
    {"error": "BAD_LENGTH"}. Tails by their own rule; fixed fields wholly within the payload are
    read, later ones absent, bytes past them ignored; shorter than the 1.0 fields: BAD_LENGTH.
    UPDATE_BEGIN's 36 bytes are not judged here: the bootloader judges them (section 8), because a
    refused UPDATE_BEGIN, of a wrong length too, must still end the update in progress."""
    _, _, layout, tail = MESSAGES[name]
    sizes = [struct.calcsize("<" + code) for _, code in layout]
    fixed = sum(sizes)
    bad = {"error": "BAD_LENGTH"}
    if tail is not None:
        rest = len(payload) - fixed
        if rest < 0 or (tail == "u16[]" and rest % 2) or (tail == "sectors[]" and rest % 12):
            return bad
        fields = dict(zip((f for f, _ in layout), struct.unpack_from("<" + "".join(c for _, c in layout), payload)))
        tail_bytes = payload[fixed:]
        if tail == "bytes":
            fields["data"] = tail_bytes.hex()
        elif tail == "u16[]":
            fields["values"] = list(struct.unpack(f"<{rest // 2}H", tail_bytes))
        else:
            fields["sectors"] = [dict(zip(("offset", "size", "crc"), struct.unpack_from("<III", tail_bytes, k)))
                                 for k in range(0, rest, 12)]
        return {"fields": fields, "absent": []}
    minimum = sum(sizes[:V1_0_FIELDS.get(name, len(layout))])
    if len(payload) < minimum:
        return bad
    fields, absent, at = {}, [], 0
    for (field, code), size in zip(layout, sizes):
        if at + size <= len(payload):
            fields[field] = struct.unpack_from("<" + code, payload, at)[0]
        else:
            absent.append(field)
        at += size
    return {"fields": fields, "absent": absent}


def length_vectors() -> list[dict]:
    """Payloads of other lengths than this version writes, and what a receiver makes of them
    (written by hand, confirmed by payload_fields)."""
    info_1_0 = {"protocol_version": 1, "flags": 0, "board_id": 2, "firmware_version": 0x000100,
                "layout_id": 0x0E9EF8AC, "cells_per_module": 256, "module_count": 1, "max_payload": 1024,
                "frame_buffers": 2, "pixel_formats": 3, "max_bit_depth": 12, "channels": 3}
    info_1_0_bytes = payload_of("INFO", {**info_1_0, "protocol_minor": 0, "acked_seq": 0, "credits": 0})[:24]
    stats_1_0 = {"frames_received": 5, "frames_shown": 4, "frames_dropped": 1, "crc_errors": 0,
                 "frame_crc_errors": 0, "framing_errors": 0, "naks_sent": 1, "refresh_hz_x100": 54400,
                 "uptime_ms": 1000, "shown_frame_id": 4, "shown_frame_crc": 0x12345678, "bit_depth": 8,
                 "brightness": 255, "credits": 2, "flags": 0}
    stats_1_0_bytes = payload_of("STATS", {**stats_1_0, "acked_seq": 0, "lsb_ns": 0, "blank_ns": 0})[:46]
    present = {"frame_id": 7, "cells": 256, "frame_crc": 0xCBF43926}
    present_bytes = payload_of("PRESENT", present)
    ack = {"acked_seq": 6, "acked_type": 0x11, "credits": 2, "frame_id": 7}
    absent_info = ["protocol_minor", "acked_seq", "credits"]
    cases = [
        ("HELLO with no payload is short", "HELLO", b"", {"error": "BAD_LENGTH"}),
        ("HELLO from a newer host with two more bytes: the extra bytes are ignored", "HELLO", b"\x02\x07\x00",
         {"fields": {"host_version": 2}, "absent": []}),
        ("PRESENT one byte short", "PRESENT", present_bytes[:-1], {"error": "BAD_LENGTH"}),
        ("PRESENT with two bytes more", "PRESENT", present_bytes + b"\xaa\x55", {"fields": present, "absent": []}),
        ("GET_STATS with a byte: ignored", "GET_STATS", b"\x00", {"fields": {}, "absent": []}),
        ("ACK from a newer device with one byte more", "ACK", payload_of("ACK", ack) + b"\x01",
         {"fields": ack, "absent": []}),
        ("INFO of a 1.0 device: 24 bytes, the 1.1 fields absent", "INFO", info_1_0_bytes,
         {"fields": info_1_0, "absent": absent_info}),
        ("INFO one byte short of 1.0", "INFO", info_1_0_bytes[:-1], {"error": "BAD_LENGTH"}),
        ("INFO cut inside acked_seq: protocol_minor read, the rest absent", "INFO", info_1_0_bytes + b"\x01\x05",
         {"fields": {**info_1_0, "protocol_minor": 1}, "absent": ["acked_seq", "credits"]}),
        ("STATS of a 1.0 device: 46 bytes", "STATS", stats_1_0_bytes,
         {"fields": stats_1_0, "absent": ["acked_seq", "lsb_ns", "blank_ns"]}),
        ("STATS one byte short of 1.0", "STATS", stats_1_0_bytes[:-1], {"error": "BAD_LENGTH"}),
        ("SET_LUT with an odd number of value bytes", "SET_LUT", b"\x00\x00\x01", {"error": "BAD_LENGTH"}),
        ("FRAME_DATA shorter than its fixed fields", "FRAME_DATA", bytes(6), {"error": "BAD_LENGTH"}),
        ("SLOT with a partial sector entry", "SLOT", bytes(19 + 5), {"error": "BAD_LENGTH"}),
    ]
    out = []
    for name, msg, payload, expect in cases:
        got = payload_fields(msg, payload)
        assert got == expect, f"{name}: expected {expect}, payload_fields gives {got}"
        out.append({"name": name, "message": msg, "type": MESSAGES[msg][0], "payload": payload.hex(), **expect})
    return out


# ---- exchanges: what a device answers (SPEC.md sections 2-5), for a fresh device of a given panel

EXCHANGE_DEVICE = {"layout": "hw_layouts/hex256.json", "cells": 256, "frame_buffers": 2,
                   "drive": {"bit_depth": 8, "lsb_ns": 200, "blank_ns": 500}}


def send(name: str, seq: int, **fields) -> dict:
    return {"send": name, "seq": seq, "fields": fields, "wire": wire(MESSAGES[name][0], seq, payload_of(name, fields)).hex()}


def send_payload(type_: int, seq: int, payload: bytes, what: str) -> dict:
    """A packet whose payload no table makes (a wrong length, a reserved type)."""
    return {"send": what, "seq": seq, "wire": wire(type_, seq, payload).hex()}


def send_raw(data: bytes, what: str) -> dict:
    return {"send": what, "wire": data.hex()}


def reply(name: str, **fields) -> dict:
    return {"name": name, "fields": fields}


def nak(seq: int, type_: str, error: str, credits: int, frame_id: int = 0xFFFF) -> dict:
    return reply("NAK", acked_seq=seq, acked_type=MESSAGES[type_][0], error=ERRORS[error], credits=credits,
                 frame_id=frame_id)


def ack(seq: int, type_: str, credits: int, frame_id: int = 0xFFFF) -> dict:
    return reply("ACK", acked_seq=seq, acked_type=MESSAGES[type_][0], credits=credits, frame_id=frame_id)


def cells_rgb888(n: int, seed: int) -> bytes:
    return bytes((seed + 7 * i) & 0xFF or 1 for i in range(3 * n))


def exchange_vectors() -> list[dict]:
    """Requests to a fresh device and the replies it must give, in order, written by hand from
    SPEC.md. A runner sends each step's wire bytes, then a PING of its own, and compares the
    replies that came before that PING's PONG with the step's `expect` (CREDITs, which a device
    may send at any time, left out); a reply matches when it has the message and every field
    given. `steps` of one exchange share one device; every exchange starts with a fresh one."""
    cells = EXCHANGE_DEVICE["cells"]
    full = cells_rgb888(cells, 3)
    part = cells_rgb888(10, 5)
    red565 = bytes.fromhex("00f8") * cells  # 0xF800 little-endian: the low byte first
    fd, pr = "FRAME_DATA", "PRESENT"
    drive = EXCHANGE_DEVICE["drive"]
    exchanges = [
        ("INFO names the HELLO and counts the free buffers (1.1)", [
            (send("HELLO", 10, host_version=1),
             [reply("INFO", protocol_version=1, protocol_minor=1, acked_seq=10, credits=2, frame_buffers=2)]),
            (send_payload(0x01, 11, b"\x02\x07\x00", "HELLO of a newer host, two bytes longer"),
             [reply("INFO", protocol_version=1, acked_seq=11, credits=2)]),
        ]),
        ("before any frame: shown id 0xFFFF with CRC 0; STATS names its GET_STATS; the drive defaults", [
            (send("GET_STATS", 5), [reply("STATS", acked_seq=5, shown_frame_id=0xFFFF, shown_frame_crc=0,
                                          credits=2, frames_shown=0, brightness=255,
                                          bit_depth=drive["bit_depth"], lsb_ns=drive["lsb_ns"],
                                          blank_ns=drive["blank_ns"])]),
            (send_raw(wire(0x03, 6, b"") + wire(0x03, 7, b""), "two GET_STATS back to back"),
             [reply("STATS", acked_seq=6), reply("STATS", acked_seq=7)]),
        ]),
        ("a refused FRAME_DATA ends the partial frame and frees its buffer", [
            (send(fd, 1, frame_id=1, format=1, offset=0, data=part.hex()), []),
            (send(fd, 2, frame_id=1, format=1, offset=20, data=part.hex()), [nak(2, fd, "BAD_OFFSET", 2, 1)]),
            (send(fd, 3, frame_id=1, format=1, offset=10, data=part.hex()), [nak(3, fd, "BAD_OFFSET", 2, 1)]),
            (send(pr, 4, frame_id=1, cells=cells, frame_crc=zlib.crc32(part)),
             [nak(4, pr, "FRAME_INCOMPLETE", 2, 1)]),
            (send("GET_STATS", 5), [reply("STATS", acked_seq=5, frames_dropped=1, frames_received=0, credits=2)]),
        ]),
        ("a format change ends the partial frame too", [
            (send(fd, 1, frame_id=2, format=1, offset=0, data=part.hex()), []),
            (send(fd, 2, frame_id=2, format=2, offset=10, data=bytes(20).hex()), [nak(2, fd, "BAD_VALUE", 2, 2)]),
            (send("GET_STATS", 3), [reply("STATS", acked_seq=3, credits=2, frames_dropped=1)]),
        ]),
        ("a new frame takes the partial frame's buffer when no other is free", [
            (send("TEST_PATTERN", 1, pattern=PATTERNS["SOLID"], r=8, g=8, b=8, period_ms=0, cell=0),
             [ack(1, "TEST_PATTERN", 2)]),
            (send(fd, 2, frame_id=3, format=1, offset=0, data=full.hex()), []),
            (send(pr, 3, frame_id=3, cells=cells, frame_crc=zlib.crc32(full)), [ack(3, pr, 1, 3)]),
            (send(fd, 4, frame_id=4, format=1, offset=0, data=part.hex()), []),
            (send(fd, 5, frame_id=5, format=1, offset=0, data=part.hex()), []),
            (send("GET_STATS", 6), [reply("STATS", acked_seq=6, credits=0, frames_dropped=1, frames_received=1,
                                          shown_frame_id=0xFFFF, shown_frame_crc=0)]),
            (send("TEST_PATTERN", 7, pattern=PATTERNS["OFF"], r=0, g=0, b=0, period_ms=0, cell=0),
             [ack(7, "TEST_PATTERN", 1)]),
        ]),
        ("frame id 0xFFFF is no frame", [
            (send(fd, 1, frame_id=0xFFFF, format=1, offset=0, data=part.hex()),
             [nak(1, fd, "BAD_VALUE", 2, 0xFFFF)]),
            (send(pr, 2, frame_id=0xFFFF, cells=cells, frame_crc=0), [nak(2, pr, "BAD_VALUE", 2, 0xFFFF)]),
        ]),
        ("the order of checks", [
            (send(fd, 1, frame_id=1, format=9, offset=9999, data="0102030405"),
             [nak(1, fd, "UNSUPPORTED_FORMAT", 2, 1)]),
            (send(fd, 2, frame_id=1, format=1, offset=9999, data="01020304"), [nak(2, fd, "BAD_LENGTH", 2, 1)]),
            (send(fd, 3, frame_id=1, format=1, offset=cells, data="010203"), [nak(3, fd, "BAD_OFFSET", 2, 1)]),
            (send(fd, 4, frame_id=1, format=1, offset=0, data=""), [nak(4, fd, "BAD_LENGTH", 2, 1)]),
            (send(fd, 5, frame_id=0xFFFF, format=9, offset=9999, data="01"), [nak(5, fd, "BAD_VALUE", 2, 0xFFFF)]),
            (send(pr, 6, frame_id=0xFFFF, cells=cells - 1, frame_crc=0), [nak(6, pr, "BAD_VALUE", 2, 0xFFFF)]),
            (send(pr, 7, frame_id=1, cells=cells - 1, frame_crc=0), [nak(7, pr, "BAD_LENGTH", 2, 1)]),
            (send_payload(0x11, 8, bytes(9), "PRESENT one byte short"), [nak(8, pr, "BAD_LENGTH", 2)]),
            (send("SET_SCAN", 9, bit_depth=13, dither=2, lsb_ns=0, blank_ns=0), [nak(9, "SET_SCAN", "BAD_VALUE", 2)]),
            (send("TEST_PATTERN", 10, pattern=PATTERNS["SOLID"], r=1, g=1, b=1, period_ms=0, cell=cells),
             [nak(10, "TEST_PATTERN", "BAD_VALUE", 2)]),
            (send("TEST_PATTERN", 11, pattern=9, r=1, g=1, b=1, period_ms=0, cell=0),
             [nak(11, "TEST_PATTERN", "BAD_VALUE", 2)]),
            (send_payload(0x31, 12, b"", "GET_SLOT without its field, to the application"),
             [nak(12, "GET_SLOT", "WRONG_MODE", 2)]),
            (send_payload(0x38, 13, b"", "a reserved update type"),
             [reply("NAK", acked_seq=13, acked_type=0x38, error=ERRORS["UNKNOWN_TYPE"], credits=2)]),
            (send_payload(0x81, 14, bytes(28), "a device type sent to the device"),
             [reply("NAK", acked_seq=14, acked_type=0x81, error=ERRORS["UNKNOWN_TYPE"], credits=2)]),
            (send_payload(0x20, 15, b"\x80\x01", "SET_BRIGHTNESS one byte longer"), [ack(15, "SET_BRIGHTNESS", 2)]),
            (send("GET_STATS", 16), [reply("STATS", acked_seq=16, brightness=128, frames_dropped=0)]),
        ]),
        ("the NAKs of unreadable packets name no packet", [
            (send_raw(b"\x13\x37\xc0\xff\xee\x00", "garbage that is no COBS"),
             [reply("NAK", acked_seq=0, acked_type=0, error=ERRORS["FRAMING"], frame_id=0xFFFF, credits=2)]),
            (send_raw(_flip_crc(wire(0x02, 3, b"hi")), "a PING with a flipped CRC bit"),
             [reply("NAK", acked_seq=0, acked_type=0, error=ERRORS["BAD_CRC"], frame_id=0xFFFF, credits=2)]),
        ]),
        ("RGB565: two bytes a cell, low byte first; the frame CRC runs over the bytes as sent", [
            (send(fd, 1, frame_id=6, format=2, offset=0, data=red565.hex()), []),
            (send(pr, 2, frame_id=6, cells=cells, frame_crc=zlib.crc32(red565)), [ack(2, pr, 2, 6)]),
        ]),
        ("settings return to their defaults at RESET", [
            (send("SET_BRIGHTNESS", 1, brightness=10), [ack(1, "SET_BRIGHTNESS", 2)]),
            (send("SET_SCAN", 2, bit_depth=0, dither=0, lsb_ns=300, blank_ns=600), [ack(2, "SET_SCAN", 2)]),
            (send("GET_STATS", 3), [reply("STATS", acked_seq=3, brightness=10, lsb_ns=300, blank_ns=600)]),
            (send("RESET", 4), [ack(4, "RESET", 2)]),
            (send("GET_STATS", 5), [reply("STATS", acked_seq=5, brightness=255, lsb_ns=drive["lsb_ns"],
                                          blank_ns=drive["blank_ns"], shown_frame_id=0xFFFF, frames_received=0)]),
        ]),
    ]
    return [{"name": name, "steps": [{**step, "expect": expect} for step, expect in steps]}
            for name, steps in exchanges]


def _flip_crc(data: bytes) -> bytes:
    """The wire bytes of a packet with one bit of its CRC flipped (re-encoded, so COBS stays valid)."""
    pk = bytearray(cobs_decode(data[:-1]))
    pk[-1] ^= 0x01
    return cobs_encode(bytes(pk)) + b"\x00"


def stream_vectors() -> list[dict]:
    """Byte streams and the exact decoder results (written by hand, confirmed by reference_decode)."""
    return small_decoder_streams() + large_decoder_streams()


def large_decoder_streams() -> list[dict]:
    """max_payload = 300: past 254 bytes a packet of zeros can encode within the bound yet decode
    one byte too long, so the decoded-length check is reached."""
    max_payload = 300
    ok = wire(0x10, 9, b"\x00" * max_payload)
    zeros_too_long = wire(0x10, 10, b"\x00" * (max_payload + 1))
    assert len(zeros_too_long) - 1 <= max_encoded(max_payload + MIN_PACKET)
    streams = [
        ("zeros of exactly max_payload", ok, [{"packet": {"type": 0x10, "seq": 9, "payload": "00" * max_payload}}]),
        ("one byte too long once decoded, though within the encoded bound", zeros_too_long + ok,
         [{"error": "OVERSIZE"}, {"packet": {"type": 0x10, "seq": 9, "payload": "00" * max_payload}}]),
    ]
    return _streams(streams, max_payload)


def _streams(streams, max_payload: int) -> list[dict]:
    out = []
    for name, data, expect in streams:
        got = reference_decode(data, max_payload)
        assert got == expect, f"{name}: expected {expect}, reference decoder gives {got}"
        out.append({"name": name, "max_payload": max_payload, "max_packet": max_payload + MIN_PACKET,
                    "input": data.hex(), "expect": expect})
    return out


def small_decoder_streams() -> list[dict]:
    max_payload = 32
    max_packet = max_payload + MIN_PACKET
    ping = wire(0x02, 1, b"hi")
    pong = wire(0x82, 2, b"")
    ev_ping = {"packet": {"type": 0x02, "seq": 1, "payload": b"hi".hex()}}
    ev_pong = {"packet": {"type": 0x82, "seq": 2, "payload": ""}}

    def corrupt(data: bytes, index: int, mask: int) -> bytes:
        b = bytearray(data)
        b[index] ^= mask
        return bytes(b)

    full = wire(0x02, 3, b"\x55" * max_payload)
    too_long = wire(0x02, 4, b"\x55" * (max_payload + 1))
    bad_crc_packet = packet(0x02, 1, b"hi")
    bad_crc_packet = bad_crc_packet[:-1] + bytes([bad_crc_packet[-1] ^ 0x01])
    streams = [
        ("one packet", ping, [ev_ping]),
        ("two packets back to back", ping + pong, [ev_ping, ev_pong]),
        ("repeated delimiters are ignored", b"\x00\x00" + ping + b"\x00\x00\x00" + pong, [ev_ping, ev_pong]),
        ("garbage before a packet is one error, then resync",
         b"\x13\x37\xc0\xff\xee\x00" + ping, [{"error": "FRAMING"}, ev_ping]),
        ("garbage that is valid COBS but too short", b"\x03\x11\x22\x00" + ping, [{"error": "SHORT"}, ev_ping]),
        ("a bit flip in the payload fails the CRC", corrupt(ping, 4, 0x10) + pong, [{"error": "BAD_CRC"}, ev_pong]),
        ("a bit flip in a COBS code byte that runs past the end", corrupt(ping, 0, 0x40) + pong,
         [{"error": "FRAMING"}, ev_pong]),
        ("a bit flip in a COBS code byte that still parses", corrupt(ping, 0, 0x02) + pong,
         [{"error": "BAD_CRC"}, ev_pong]),
        ("a flipped CRC byte", cobs_encode(bad_crc_packet) + b"\x00" + pong, [{"error": "BAD_CRC"}, ev_pong]),
        ("a bit flip that makes a zero splits the packet",
         ping[:3] + b"\x00" + ping[4:] + pong, [{"error": "SHORT"}, {"error": "FRAMING"}, ev_pong]),
        ("a truncated packet swallows the next one", ping[:-4] + pong, [{"error": "BAD_CRC"}]),
        ("a truncated packet then a flush delimiter", ping[:-4] + b"\x00" + pong,
         [{"error": "FRAMING"}, ev_pong]),
        ("a packet of exactly max_payload", full,
         [{"packet": {"type": 0x02, "seq": 3, "payload": "55" * max_payload}}]),
        ("one byte over max_payload is oversize", too_long + ping, [{"error": "OVERSIZE"}, ev_ping]),
        ("a long run without delimiter is oversize once", b"\x41" * 500 + b"\x00" + ping,
         [{"error": "OVERSIZE"}, ev_ping]),
        ("a stream ending mid-packet yields nothing yet", ping + pong[:-1], [ev_ping]),
        ("a lone zero-length COBS block", b"\x01\x00" + ping, [{"error": "SHORT"}, ev_ping]),
        ("a 6-byte packet whose last 4 bytes are a valid CRC is still short",
         cobs_encode(b"\x02\x01" + struct.pack("<I", zlib.crc32(b"\x02\x01"))) + b"\x00" + ping,
         [{"error": "SHORT"}, ev_ping]),
        ("invalid COBS exactly at the encoded bound is a framing error",
         b"\xff" + b"\x41" * (max_encoded(max_packet) - 1) + b"\x00" + ping, [{"error": "FRAMING"}, ev_ping]),
        ("invalid COBS one byte over the encoded bound is oversize",
         b"\xff" + b"\x41" * max_encoded(max_packet) + b"\x00" + ping, [{"error": "OVERSIZE"}, ev_ping]),
    ]
    return _streams(streams, max_payload)


def hid_vectors() -> list[dict]:
    """The byte stream carried in 64-byte HID reports: [count, count stream bytes, zero padding]."""
    stream = wire(0x02, 1, bytes(range(1, 101)))  # 100-byte payload: 109 stream bytes
    return [{"name": "a 109-byte stream in two reports", "stream": stream.hex(),
             "reports": [r.hex() for r in to_reports(stream)]}]


def to_reports(stream: bytes) -> list[bytes]:
    return [(bytes([len(stream[k:k + 63])]) + stream[k:k + 63]).ljust(64, b"\x00")
            for k in range(0, len(stream), 63)]


def reference_hid_decode(reports: list[bytes], max_payload: int) -> list[dict]:
    """A report whose count exceeds 63 drops the partial frame and counts one FRAMING."""
    events, pending = [], b""
    for report in reports:
        if report[0] > 63:
            events.append({"error": "FRAMING"})
            pending = b""
            continue
        pending += report[1:1 + report[0]]
        done = pending.rfind(b"\x00") + 1
        events += reference_decode(pending[:done], max_payload)
        pending = pending[done:]
    return events


def hid_stream_vectors() -> list[dict]:
    """Report sequences, including bad reports, with the exact decoder results."""
    max_payload = 32
    ping, pong = wire(0x02, 1, b"hi"), wire(0x82, 2, b"")
    ev_ping = {"packet": {"type": 0x02, "seq": 1, "payload": b"hi".hex()}}
    ev_pong = {"packet": {"type": 0x82, "seq": 2, "payload": ""}}
    bad = bytes([64]) + b"\x01" * 63
    keep_alive = bytes(64)
    cases = [
        ("packets split across reports", to_reports(ping[:5]) + to_reports(ping[5:] + pong), [ev_ping, ev_pong]),
        ("a keep-alive report carries nothing", to_reports(ping) + [keep_alive] + to_reports(pong),
         [ev_ping, ev_pong]),
        ("a count over 63 mid-packet drops the partial packet", to_reports(ping[:5]) + [bad] + to_reports(pong),
         [{"error": "FRAMING"}, ev_pong]),
        ("a count over 63 between packets is one framing error", to_reports(ping) + [bad] + to_reports(pong),
         [ev_ping, {"error": "FRAMING"}, ev_pong]),
    ]
    out = []
    for name, reports, expect in cases:
        got = reference_hid_decode(reports, max_payload)
        assert got == expect, f"{name}: expected {expect}, reference decoder gives {got}"
        out.append({"name": name, "max_payload": max_payload, "reports": [r.hex() for r in reports],
                    "expect": expect})
    return out


def document() -> dict[str, dict]:
    constants = {"protocol_version": PROTOCOL_VERSION, "protocol_minor": PROTOCOL_MINOR, "header": "type u8, seq u16 LE",
                 "min_packet": MIN_PACKET,
                 "types": {name: t for name, (t, _, _, _) in MESSAGES.items()},
                 "errors": ERRORS, "pixel_formats": PIXEL_FORMATS, "patterns": PATTERNS, "boards": BOARDS,
                 "update": UPDATE,
                 "reserved_update_types": {"host": [0x38, 0x3F], "device": [0xB2, 0xBF]}}
    return {"constants.json": constants,
            "messages.json": {"messages": message_vectors(), "lengths": length_vectors()},
            "streams.json": {"streams": stream_vectors()},
            "exchanges.json": {"device": EXCHANGE_DEVICE, "exchanges": exchange_vectors()}, "hid.json": {"reports": hid_vectors(), "report_streams": hid_stream_vectors()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args()
    stale = []
    for name, doc in document().items():
        text = json.dumps(doc, indent=1) + "\n"
        path = HERE / name
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
    if stale:
        print(f"stale vectors: {', '.join(stale)} (run protocol/vectors/generate.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
