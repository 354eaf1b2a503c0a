"""The Python codec against the shared vectors in protocol/vectors (the C codec passes the same)."""
import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from latpanel.protocol import constants
from latpanel.protocol.constants import ErrorCode, MsgType, Pattern, PixelFormat
from latpanel.protocol.framing import FrameError, Packet, StreamDecoder, encode_packet, packet_bytes
from latpanel.protocol.hid import REPORT_SIZE, HidDecoder, report_bytes, to_reports
from latpanel.protocol.messages import MESSAGE_CLASSES, decode_packet, encode, field_names, wire

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "protocol" / "vectors"


def load(name):
    return json.loads((VECTORS / name).read_text())


MESSAGES = load("messages.json")["messages"]
STREAMS = load("streams.json")["streams"]
HID = load("hid.json")["reports"]
HID_STREAMS = load("hid.json")["report_streams"]
CONSTANTS = load("constants.json")


def message_of(vector):
    cls = MESSAGE_CLASSES[MsgType(vector["type"])]
    fields = dict(vector["fields"])
    if "data" in fields:
        fields["data"] = bytes.fromhex(fields["data"])
    if "values" in fields:
        fields["values"] = tuple(fields["values"])
    return cls(**fields)


def event_of(expect):
    if "error" in expect:
        return FrameError(ErrorCode[expect["error"]])
    p = expect["packet"]
    return Packet(p["type"], p["seq"], bytes.fromhex(p["payload"]))


def ids(vectors):
    return [f"{k}-{v['name']}" for k, v in enumerate(vectors)]


def test_committed_vectors_are_what_the_generator_writes():
    run = subprocess.run([sys.executable, str(VECTORS / "generate.py"), "--check"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


# --- constants ---------------------------------------------------------------------------------

def test_constants_match_constants_json():
    assert set(CONSTANTS) == {"protocol_version", "header", "min_packet", "types", "errors",
                              "pixel_formats", "patterns", "update", "reserved_update_types"}
    assert constants.PROTOCOL_VERSION == CONSTANTS["protocol_version"]
    assert constants.MIN_PACKET == CONSTANTS["min_packet"]
    assert CONSTANTS["header"] == "type u8, seq u16 LE" and constants.HEADER_SIZE == 3
    for enum, key in [(MsgType, "types"), (ErrorCode, "errors"), (PixelFormat, "pixel_formats"),
                      (Pattern, "patterns")]:
        assert {m.name: m.value for m in enum} == CONSTANTS[key], key
    assert {k: list(v) for k, v in constants.RESERVED_UPDATE_TYPES.items()} == \
        CONSTANTS["reserved_update_types"]


def test_update_constants_match_constants_json():
    update = CONSTANTS["update"]
    assert set(update) == {"enter_bootloader_key", "image_header_size", "slot_sectors_per_reply", "image_state",
                           "info_flags", "flash_write_overhead"}
    assert constants.ENTER_BOOTLOADER_KEY == update["enter_bootloader_key"]
    assert constants.ENTER_BOOTLOADER_KEY.to_bytes(4, "little") == b"BOOT"
    assert constants.IMAGE_HEADER_SIZE == update["image_header_size"]
    assert constants.FLASH_WRITE_OVERHEAD == update["flash_write_overhead"]
    assert constants.SLOT_SECTORS_PER_REPLY == update["slot_sectors_per_reply"]
    assert 19 + 12 * constants.SLOT_SECTORS_PER_REPLY <= 1024 < 19 + 12 * (constants.SLOT_SECTORS_PER_REPLY + 1)
    assert {m.name: m.value for m in constants.ImageState} == update["image_state"]
    assert {m.name: m.value for m in constants.InfoFlag} == update["info_flags"]


def test_reserved_update_types_are_free():
    for lo, hi in constants.RESERVED_UPDATE_TYPES.values():
        assert not any(lo <= t <= hi for t in MsgType)


# --- messages ----------------------------------------------------------------------------------

def test_every_message_type_has_a_vector_and_a_class():
    assert {MsgType(v["type"]) for v in MESSAGES} == set(MsgType) == set(MESSAGE_CLASSES)
    for v in MESSAGES:
        assert MESSAGE_CLASSES[MsgType(v["type"])].TYPE.name == v["name"]


@pytest.mark.parametrize("vector", MESSAGES, ids=ids(MESSAGES))
def test_message_fields_encode_to_payload_packet_and_wire(vector):
    msg = message_of(vector)
    assert list(field_names(msg)) == list(vector["fields"])
    payload = encode(msg)
    assert payload.hex() == vector["payload"]
    assert packet_bytes(vector["type"], vector["seq"], payload).hex() == vector["packet"]
    assert encode_packet(vector["type"], vector["seq"], payload).hex() == vector["wire"]
    assert wire(msg, vector["seq"]).hex() == vector["wire"]


@pytest.mark.parametrize("vector", MESSAGES, ids=ids(MESSAGES))
def test_message_wire_decodes_to_fields(vector):
    payload = bytes.fromhex(vector["payload"])
    events = StreamDecoder(max_payload=len(payload)).feed(bytes.fromhex(vector["wire"]))
    assert events == [Packet(vector["type"], vector["seq"], payload)]
    assert decode_packet(events[0]) == message_of(vector)


# --- streams -----------------------------------------------------------------------------------

def chunkings(data, seed):
    """All at once, one byte at a time, every split in two, and some random splits."""
    yield [data]
    yield [data[k:k + 1] for k in range(len(data))]
    for k in range(1, len(data)):
        yield [data[:k], data[k:]]
    rng = random.Random(seed)
    for _ in range(20):
        cuts = sorted(rng.sample(range(1, len(data)), min(len(data) - 1, rng.randint(1, 12))))
        yield [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)])]


@pytest.mark.parametrize("vector", STREAMS, ids=ids(STREAMS))
def test_stream_gives_the_exact_events_in_every_chunking(vector):
    data = bytes.fromhex(vector["input"])
    expect = [event_of(e) for e in vector["expect"]]
    assert vector["max_packet"] == vector["max_payload"] + constants.MIN_PACKET
    for k, chunks in enumerate(chunkings(data, seed=vector["name"])):
        decoder = StreamDecoder(vector["max_payload"])
        got = []
        for chunk in chunks:
            got += decoder.feed(chunk)
        assert got == expect, f"chunking {k}: {[len(c) for c in chunks]}"


@pytest.mark.parametrize("vector", STREAMS, ids=ids(STREAMS))
def test_stream_through_hid_reports_gives_the_same_events(vector):
    data = bytes.fromhex(vector["input"])
    expect = [event_of(e) for e in vector["expect"]]
    assert HidDecoder(vector["max_payload"]).feed_reports(to_reports(data)) == expect


# --- HID ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("vector", HID, ids=ids(HID))
def test_hid_stream_to_reports_and_back(vector):
    stream = bytes.fromhex(vector["stream"])
    reports = [bytes.fromhex(r) for r in vector["reports"]]
    assert all(len(r) == REPORT_SIZE for r in reports)
    assert to_reports(stream) == reports
    assert b"".join(report_bytes(r) for r in reports) == stream
    expect = StreamDecoder(len(stream)).feed(stream)
    assert len(expect) == 1 and isinstance(expect[0], Packet)
    assert HidDecoder(len(stream)).feed_reports(reports) == expect


@pytest.mark.parametrize("vector", HID_STREAMS, ids=ids(HID_STREAMS))
def test_hid_report_streams_give_exactly_the_expected_events(vector):
    reports = [bytes.fromhex(r) for r in vector["reports"]]
    expect = [event_of(e) for e in vector["expect"]]
    assert HidDecoder(vector["max_payload"]).feed_reports(reports) == expect


def test_hid_count_over_63_discards_the_partial_frame_and_reports_framing():
    ping = encode_packet(MsgType.PING, 1, b"hi")
    pong = encode_packet(MsgType.PONG, 2, b"")
    bad = bytes([64]) + ping[:63].ljust(63, b"\x01")
    decoder = HidDecoder(32)
    got = decoder.feed_reports([*to_reports(ping[:5]), bad, *to_reports(pong)])
    assert got == [FrameError(ErrorCode.FRAMING), Packet(MsgType.PONG, 2, b"")]
    assert decoder.stream.pending == 0
