"""DDP datagram decoder (latpanel.bridge.ddp) against the 3waylabs layout,
http://www.3waylabs.com/ddp/.

Expected bytes are written out here byte by byte from the specification's "Packet Format" and
from what real senders put on the wire (LX Studio's DDPDatagram: 0x41, 0x00, 0x00 (data type
undefined), 0x01, offset 4 bytes MSB first, length 2 bytes MSB first; the specification's example
code: flags1 = DDP_FLAGS1_VER1 (0x40) | PUSH (0x01), type = 1, id = DDP_ID_DISPLAY (1)).
"""
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latpanel.bridge import ddp
from latpanel.bridge.errors import PacketError


def test_lx_studio_style_datagram_two_pixels():
    datagram = bytes(
        [
            0x41,  # byte 0: VV=01 (version 1), P (push) set           -- LX Studio buffer[0]
            0x00,  # byte 1: sequence 0 = not used
            0x00,  # byte 2: data type 0, "set to zero if not used or undefined"
            0x01,  # byte 3: destination ID 1 = default output device
            0x00, 0x00, 0x00, 0x00,  # bytes 4-7: data offset 0, MSB first
            0x00, 0x06,  # bytes 8-9: data length 6, MSB first
            0xFF, 0x00, 0x00, 0x00, 0x80, 0x00,  # data: red, half green
        ]
    )
    p = ddp.parse(datagram)
    assert p.version == 1
    assert p.push and not p.query and not p.reply and not p.storage
    assert p.timecode is None and not p.has_timecode
    assert p.sequence == 0
    assert p.data_type == 0x00
    assert p.destination == 1
    assert p.offset == 0
    assert p.length == 6
    assert p.data == bytes([0xFF, 0, 0, 0, 0x80, 0])


def test_rgb8_type_offset_sequence():
    datagram = bytes(
        [
            0x40,  # version 1, no flags
            0x07,  # sequence 7 (high nibble reserved)
            0x0B,  # C=0 R=0 TTT=001 (RGB) SSS=011 (8 bits per element)
            0x01,
            0x00, 0x00, 0x05, 0xA0,  # offset 1440 = DDP_MAX_DATALEN (480*3)
            0x00, 0x03,
            0x01, 0x02, 0x03,
        ]
    )
    p = ddp.parse(datagram)
    assert (p.sequence, p.data_type, p.offset) == (7, 0x0B, 1440)
    assert (p.length, p.data) == (3, b"\x01\x02\x03")
    assert not p.push


def test_spec_example_type_1_and_reserved_sequence_bits_ignored():
    # the spec's example code: dh.type = 1; byte 1's high nibble "reserved for future use"
    p = ddp.parse(bytes([0x41, 0xF3, 0x01, 0x01, 0, 0, 0, 0, 0, 0]))
    assert p.sequence == 3 and p.data_type == 1 and p.data == b"" and p.push


def test_timecode_header_is_14_bytes():
    datagram = bytes(
        [
            0x51,  # version 1, T (0x10) and P (0x01)
            0x01, 0x0B, 0x01,
            0x00, 0x00, 0x00, 0x00,
            0x00, 0x03,
            0x12, 0x34, 0x80, 0x00,  # bytes 10-13: timecode, 16 bits seconds . 16 bits fraction
            0x0A, 0x0B, 0x0C,  # byte 14: start of data
        ]
    )
    p = ddp.parse(datagram)
    assert p.timecode == 0x12348000 and p.has_timecode
    assert p.data == b"\x0a\x0b\x0c" and p.length == 3


def test_status_query_has_no_data_field():
    # the spec's discovery: flags1 = VER1 | QUERY, id = DDP_ID_STATUS (251), len = 0
    p = ddp.parse(bytes([0x42, 0x00, 0x00, 0xFB, 0, 0, 0, 0, 0, 0]))
    assert p.query and p.destination == ddp.ID_STATUS and p.data == b""
    # "for Queries, this specifies size of data to read, no data field follows header"
    p = ddp.parse(bytes([0x42, 0x00, 0x00, 0x01, 0, 0, 0, 0, 0x01, 0x00]))
    assert p.query and p.length == 256 and p.data == b""


def test_reply_carries_data_even_with_query_bit():
    # "if Reply, Q flag is ignored"
    p = ddp.parse(bytes([0x47, 0, 0, 0xFB, 0, 0, 0, 0, 0, 2]) + b"{}")
    assert p.reply and p.push and p.data == b"{}"
    assert p.storage is False


def test_storage_flag():
    p = ddp.parse(bytes([0x48, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0x05]))
    assert p.storage and p.data == b"\x05"


@pytest.mark.parametrize(
    "datagram, cause",
    [
        (b"", "short"),
        (bytes([0x41, 0, 0, 1, 0, 0, 0, 0, 0]), "short"),  # 9 bytes
        (bytes([0x01, 0, 0, 1, 0, 0, 0, 0, 0, 0]), "bad_version"),  # VV = 00
        (bytes([0x81, 0, 0, 1, 0, 0, 0, 0, 0, 0]), "bad_version"),  # VV = 10
        (bytes([0xC1, 0, 0, 1, 0, 0, 0, 0, 0, 0]), "bad_version"),  # VV = 11
        (bytes([0x51, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 2, 3]), "short"),  # T set, 13 bytes
        (bytes([0x41, 0, 0x1B, 1, 0, 0, 0, 0, 0, 0]), "data_type"),  # RGBW 8-bit
        (bytes([0x41, 0, 0x0C, 1, 0, 0, 0, 0, 0, 0]), "data_type"),  # RGB 16-bit
        (bytes([0x41, 0, 0x13, 1, 0, 0, 0, 0, 0, 0]), "data_type"),  # HSL 8-bit
        (bytes([0x41, 0, 0x8B, 1, 0, 0, 0, 0, 0, 0]), "data_type"),  # customer-defined
        (bytes([0x41, 0, 0, 1, 0, 0, 0, 0, 0, 3, 1, 2]), "short"),  # length 3, 2 data bytes
        (bytes([0x41, 0, 0, 1, 0, 0, 0, 0, 0, 1, 1, 2]), "bad_length"),  # length 1, 2 data bytes
        (bytes([0x42, 0, 0, 1, 0, 0, 0, 0, 0, 1, 1]), "bad_length"),  # query with a data field
    ],
)
def test_dropped(datagram, cause):
    with pytest.raises(PacketError) as e:
        ddp.parse(datagram)
    assert e.value.cause == cause


def test_packet_is_frozen():
    p = ddp.parse(bytes([0x41, 0, 0, 1, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(AttributeError):
        p.offset = 3  # type: ignore[misc]


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=64))
def test_garbage_raises_only_packet_error(datagram):
    try:
        p = ddp.parse(datagram)
    except PacketError as e:
        assert e.cause in {"short", "bad_version", "data_type", "bad_length"}
    else:
        assert p.version == 1 and 0 <= p.sequence <= 15
        header = 14 if p.has_timecode else 10
        assert len(datagram) == header + len(p.data)


@settings(max_examples=200, deadline=None)
@given(
    flags=st.integers(0, 0x3F),
    seq=st.integers(0, 255),
    dtype=st.sampled_from([0x00, 0x01, 0x0B]),
    dest=st.integers(0, 255),
    offset=st.integers(0, 2**32 - 1),
    data=st.binary(max_size=64),
    timecode=st.integers(0, 2**32 - 1),
)
def test_fields_round_trip_from_layout(flags, seq, dtype, dest, offset, data, timecode):
    flags |= 0x40
    query_only = bool(flags & 0x02) and not flags & 0x04
    length = len(data)
    if query_only:
        data = b""
    header = bytes([flags, seq, dtype, dest])
    header += offset.to_bytes(4, "big") + length.to_bytes(2, "big")
    if flags & 0x10:
        header += timecode.to_bytes(4, "big")
    p = ddp.parse(header + data)
    assert p.push == bool(flags & 1) and p.query == bool(flags & 2)
    assert p.reply == bool(flags & 4) and p.storage == bool(flags & 8)
    assert p.timecode == (timecode if flags & 0x10 else None)
    assert (p.sequence, p.data_type, p.destination, p.offset, p.length, p.data) == (
        seq & 0x0F, dtype, dest, offset, length, data
    )
