"""Open Pixel Control stream decoder (latpanel.bridge.opc) against http://openpixelcontrol.org/.

Expected bytes are written out byte by byte from the specification: "a 4-byte header followed by
a variable-length data block: channel, command, length (n) high byte, low byte, n bytes of message
data"; command 0 = set 8-bit pixel colours, command 255 = system exclusive (first two data bytes
a system ID; 0x00 0x01 is Fadecandy's, per the Fadecandy server documentation).
"""
from hypothesis import given, settings
from hypothesis import strategies as st

from latpanel.bridge import opc


def test_set_pixel_colours_message():
    stream = bytes(
        [
            0x01,  # channel 1
            0x00,  # command 0: set 8-bit pixel colours
            0x00, 0x06,  # length 6, high byte first
            0xFF, 0x00, 0x00,  # pixel 0: red
            0x00, 0x00, 0xFF,  # pixel 1: blue
        ]
    )
    d = opc.OpcDecoder()
    (m,) = d.feed(stream)
    assert m == opc.OpcMessage(channel=1, command=0, data=b"\xff\x00\x00\x00\x00\xff")
    assert m.is_set_pixels and not m.is_sysex
    assert d.pending == 0 and d.messages == 1


def test_broadcast_sysex_and_other_commands_are_returned():
    stream = bytes([0x00, 0xFF, 0x00, 0x03, 0x00, 0x01, 0x7F])  # sysex, system ID 0x0001
    stream += bytes([0x02, 0x02, 0x00, 0x00])  # channel 2, command 2, empty
    d = opc.OpcDecoder()
    a, b = d.feed(stream)
    assert (a.channel, a.command, a.data, a.is_sysex) == (0, 255, b"\x00\x01\x7f", True)
    assert (b.channel, b.command, b.data) == (2, 2, b"")


def test_byte_by_byte_and_pending():
    stream = bytes([0x03, 0x00, 0x00, 0x03, 0x10, 0x20, 0x30])
    d = opc.OpcDecoder()
    got = []
    for i, byte in enumerate(stream):
        got += d.feed(bytes([byte]))
        if i < len(stream) - 1:
            assert d.pending == i + 1 and not got
    assert got == [opc.OpcMessage(3, 0, b"\x10\x20\x30")]
    assert d.feed(b"") == []


def test_largest_message_and_bounded_buffer():
    data = bytes(range(256)) * 255 + bytes(255)  # 65535 bytes
    stream = bytes([0x01, 0x00, 0xFF, 0xFF]) + data
    d = opc.OpcDecoder()
    assert d.feed(stream[:-1]) == []
    assert d.pending == opc.MAX_BUFFER - 1
    (m,) = d.feed(stream[-1:] + bytes([0x01, 0x00]))
    assert m.data == data and d.pending == 2
    assert d.reset() == 2 and d.pending == 0


def _message(channel, command, data):
    return bytes([channel, command, len(data) >> 8, len(data) & 0xFF]) + data


messages_st = st.lists(
    st.tuples(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=300)), max_size=8
)


@settings(max_examples=200, deadline=None)
@given(messages=messages_st, cuts=st.lists(st.integers(0, 4000), max_size=20))
def test_same_messages_whatever_the_chunking(messages, cuts):
    stream = b"".join(_message(*m) for m in messages)
    bounds = sorted({c for c in cuts if c < len(stream)} | {0, len(stream)})
    d = opc.OpcDecoder()
    got = []
    for a, b in zip(bounds, bounds[1:]):
        got += d.feed(stream[a:b])
        assert d.pending < opc.MAX_BUFFER
    assert [(m.channel, m.command, m.data) for m in got] == messages
    assert d.pending == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=200), max_size=10))
def test_garbage_never_raises_and_stays_bounded(chunks):
    d = opc.OpcDecoder()
    total = 0
    for c in chunks:
        for m in d.feed(c):
            total += 4 + len(m.data)
        assert d.pending < opc.MAX_BUFFER
    assert total + d.pending == sum(map(len, chunks))
