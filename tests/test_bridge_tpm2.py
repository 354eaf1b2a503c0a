"""TPM2.net datagrams and the TPM2 serial stream (latpanel.bridge.tpm2), against the TPM2 and
TPM2.net specifications (tpm2.de): TPM2.net = 0x9C, packet type (0xDA data, 0xC0 command,
0xAA requested response), frame size high/low, packet number, number of packets, data, 0x36;
serial TPM2 = 0xC9, block type, frame size high/low, data, 0x36.

A real implementation's serial bytes: coral/tpm2net examples/demo.rs parses
[0xC9, 0xC0, 0x00, 0x05, 128, 0, 32, 64, 255, 0x36] (a command block, 5 data bytes).
"""
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge_helpers import feed_chunked
from latpanel.bridge import tpm2
from latpanel.bridge.errors import PacketError

CORAL_DEMO = bytes([0xC9, 0xC0, 0x00, 0x05, 128, 0, 32, 64, 255, 0x36])


# --- TPM2.net ---------------------------------------------------------------------------------


def test_net_data_frame():
    datagram = bytes(
        [
            0x9C,  # block start (TPM2.net)
            0xDA,  # packet type: data frame
            0x00, 0x06,  # frame size 6, high byte first
            0x01,  # packet number 1
            0x01,  # number of packets 1
            0x10, 0x20, 0x30, 0x40, 0x50, 0x60,  # data: two RGB pixels
            0x36,  # block end
        ]
    )
    p = tpm2.parse_net(datagram)
    assert p == tpm2.Tpm2NetPacket(0xDA, 1, 1, bytes([0x10, 0x20, 0x30, 0x40, 0x50, 0x60]))
    assert p.is_data


def test_net_split_frame_second_of_three_and_command():
    p = tpm2.parse_net(bytes([0x9C, 0xDA, 0x00, 0x03, 0x02, 0x03, 1, 2, 3, 0x36]))
    assert (p.packet_number, p.packet_count, p.data) == (2, 3, b"\x01\x02\x03")
    p = tpm2.parse_net(bytes([0x9C, 0xC0, 0x00, 0x00, 0x01, 0x01, 0x36]))
    assert p.packet_type == tpm2.TYPE_COMMAND and p.data == b"" and not p.is_data
    p = tpm2.parse_net(bytes([0x9C, 0xAA, 0x00, 0x01, 0x01, 0x01, 0x7E, 0x36]))
    assert p.packet_type == tpm2.TYPE_RESPONSE and p.data == b"\x7e"


def test_net_large_size_field():
    data = bytes(1490)
    p = tpm2.parse_net(bytes([0x9C, 0xDA, 0x05, 0xD2, 1, 1]) + data + b"\x36")  # 0x05D2 = 1490
    assert len(p.data) == 1490


@pytest.mark.parametrize(
    "datagram, cause",
    [
        (b"", "short"),
        (bytes([0x9C, 0xDA, 0x00, 0x00, 0x01, 0x01]), "short"),  # no end byte
        (bytes([0xC9, 0xDA, 0x00, 0x00, 0x01, 0x01, 0x36]), "bad_identifier"),  # serial start
        (bytes([0x9C, 0xDB, 0x00, 0x00, 0x01, 0x01, 0x36]), "bad_type"),
        (bytes([0x9C, 0xDA, 0x00, 0x02, 0x01, 0x01, 0xAA, 0x36]), "short"),
        (bytes([0x9C, 0xDA, 0x00, 0x01, 0x01, 0x01, 0xAA, 0xBB, 0x36]), "bad_length"),
        (bytes([0x9C, 0xDA, 0x00, 0x01, 0x01, 0x01, 0xAA, 0x37]), "bad_end"),
    ],
)
def test_net_dropped(datagram, cause):
    with pytest.raises(PacketError) as e:
        tpm2.parse_net(datagram)
    assert e.value.cause == cause


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=40))
def test_net_garbage_raises_only_packet_error(datagram):
    try:
        p = tpm2.parse_net(datagram)
    except PacketError as e:
        assert e.cause in {"short", "bad_identifier", "bad_type", "bad_length", "bad_end"}
    else:
        assert len(datagram) == 7 + len(p.data)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from([0xDA, 0xC0, 0xAA]), st.integers(0, 255), st.integers(0, 255),
    st.binary(max_size=100),
)
def test_net_fields_from_layout(ptype, number, count, data):
    datagram = bytes([0x9C, ptype, len(data) >> 8, len(data) & 0xFF, number, count])
    datagram += data + b"\x36"
    assert tpm2.parse_net(datagram) == tpm2.Tpm2NetPacket(ptype, number, count, data)


# --- serial TPM2 ------------------------------------------------------------------------------


def test_serial_coral_demo_block():
    d = tpm2.Tpm2SerialDecoder()
    (b,) = d.feed(CORAL_DEMO)
    assert b == tpm2.Tpm2Block(0xC0, bytes([128, 0, 32, 64, 255]))
    assert d.dropped == 0 and d.pending == 0 and d.blocks == 1


def test_serial_data_block_after_garbage():
    stream = b"\x00\x36\xff" + bytes([0xC9, 0xDA, 0x00, 0x03, 0x01, 0x02, 0x03, 0x36])
    d = tpm2.Tpm2SerialDecoder()
    (b,) = d.feed(stream)
    assert b.is_data and b.data == b"\x01\x02\x03"
    assert d.dropped == 3


def test_serial_resync_after_false_start():
    # a 0xC9 with an unknown type, then one whose end byte is wrong and that hides a real block
    real = bytes([0xC9, 0xDA, 0x00, 0x01, 0x55, 0x36])
    stream = bytes([0xC9, 0x01]) + bytes([0xC9, 0xDA, 0x00, 0x06]) + real + b"\x00"
    d = tpm2.Tpm2SerialDecoder()
    blocks = d.feed(stream)
    assert blocks == [tpm2.Tpm2Block(0xDA, b"\x55")]
    assert d.bad_blocks == 2
    # dropped: C9 01 (start rejected: 1, then 0x01 skipped), C9 DA 00 06 (start rejected, 3
    # skipped), and the trailing 00
    assert d.dropped == 2 + 4 + 1 and d.pending == 0


def test_serial_max_size_rejects_big_headers_at_once():
    d = tpm2.Tpm2SerialDecoder(max_size=16)
    blocks = d.feed(bytes([0xC9, 0xDA, 0xFF, 0xFF]) + CORAL_DEMO)
    assert blocks == [tpm2.Tpm2Block(0xC0, bytes([128, 0, 32, 64, 255]))]
    assert d.bad_blocks == 1 and d.dropped == 4


def test_serial_waits_for_a_whole_block():
    d = tpm2.Tpm2SerialDecoder()
    assert d.feed(CORAL_DEMO[:-1]) == [] and d.pending == len(CORAL_DEMO) - 1
    assert len(d.feed(CORAL_DEMO[-1:])) == 1


def _block(btype, data):
    return bytes([0xC9, btype, len(data) >> 8, len(data) & 0xFF]) + data + b"\x36"




blocks_st = st.lists(
    st.tuples(st.sampled_from([0xDA, 0xC0, 0xAA]), st.binary(max_size=120)), max_size=6
)


@settings(max_examples=200, deadline=None)
@given(blocks=blocks_st, cuts=st.lists(st.integers(0, 1000), max_size=20))
def test_serial_same_blocks_whatever_the_chunking(blocks, cuts):
    stream = b"".join(_block(*b) for b in blocks)
    d = tpm2.Tpm2SerialDecoder()
    got = feed_chunked(d, stream, cuts)
    assert [(b.block_type, b.data) for b in got] == blocks
    assert d.dropped == 0 and d.pending == 0


@settings(max_examples=300, deadline=None)
@given(
    stream=st.binary(max_size=300).map(lambda b: b.replace(b"\xc9", b"\xc8")),
    blocks=blocks_st,
    cuts=st.lists(st.integers(0, 1500), max_size=20),
)
def test_serial_blocks_found_between_garbage_without_start_bytes(stream, blocks, cuts):
    # garbage with no 0xC9 in it cannot start a block, so every real block is found
    joined = stream + b"".join(_block(*b) + stream for b in blocks)
    d = tpm2.Tpm2SerialDecoder()
    got = feed_chunked(d, joined, cuts)
    assert [(b.block_type, b.data) for b in got] == blocks
    assert d.dropped == len(stream) * (len(blocks) + 1)


@settings(max_examples=300, deadline=None)
@given(
    data=st.binary(max_size=600),
    cuts=st.lists(st.integers(0, 600), max_size=20),
    max_size=st.sampled_from([0, 8, 300, tpm2.MAX_SIZE]),
)
def test_serial_garbage_never_raises_and_chunking_does_not_matter(data, cuts, max_size):
    whole = tpm2.Tpm2SerialDecoder(max_size)
    expected = whole.feed(data)
    d = tpm2.Tpm2SerialDecoder(max_size)
    got = feed_chunked(d, data, cuts)
    assert got == expected
    assert (d.dropped, d.pending, d.bad_blocks) == (whole.dropped, whole.pending, whole.bad_blocks)
    assert d.dropped + d.pending + sum(5 + len(b.data) for b in got) == len(data)


@settings(max_examples=300, deadline=None)
@given(
    data=st.lists(
        st.sampled_from([b"\xc9", b"\xda", b"\xc0", b"\xaa", b"\x00", b"\x01", b"\x36", b"\xff"]),
        max_size=300,
    ).map(b"".join),
    cuts=st.lists(st.integers(0, 300), max_size=20),
    max_size=st.sampled_from([0, 1, 2, tpm2.MAX_SIZE]),
)
def test_serial_near_miss_tokens(data, cuts, max_size):
    # bytes drawn from the protocol's own markers, so headers, sizes and end bytes often line up
    whole = tpm2.Tpm2SerialDecoder(max_size)
    expected = whole.feed(data)
    d = tpm2.Tpm2SerialDecoder(max_size)
    assert feed_chunked(d, data, cuts) == expected
    assert d.dropped + d.pending + sum(5 + len(b.data) for b in expected) == len(data)
    for b in expected:
        assert b.block_type in tpm2.TYPES and len(b.data) <= max_size


@settings(max_examples=200, deadline=None)
@given(
    blocks=blocks_st,
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4),
    cuts=st.lists(st.integers(0, 1000), max_size=10),
)
def test_serial_corrupted_stream_never_raises(blocks, flips, cuts):
    stream = bytearray(b"".join(_block(*b) for b in blocks))
    for where, value in flips:
        if stream:
            stream[where % len(stream)] = value
    whole = tpm2.Tpm2SerialDecoder()
    expected = whole.feed(bytes(stream))
    assert feed_chunked(tpm2.Tpm2SerialDecoder(), bytes(stream), cuts) == expected
