"""Adalight stream decoder (latpanel.bridge.adalight).

Expected bytes are written out byte by byte from the protocol as Adafruit's LEDstream reads it
and Hyperion's LedDeviceAdalight / Prismatik write it: "Ada", LED count - 1 high byte, low byte,
checksum = high ^ low ^ 0x55, then R G B per LED.
"""
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge_helpers import feed_chunked
from latpanel.bridge import adalight


def test_one_led_frame():
    stream = bytes(
        [
            0x41, 0x64, 0x61,  # "Ada"
            0x00, 0x00,  # count - 1 = 0: one LED
            0x55,  # checksum 0x00 ^ 0x00 ^ 0x55
            0xFF, 0x80, 0x01,  # R G B
        ]
    )
    d = adalight.AdalightDecoder()
    (f,) = d.feed(stream)
    assert f == adalight.AdalightFrame(leds=1, data=b"\xff\x80\x01")
    assert d.dropped == 0 and d.pending == 0 and d.frames == 1


def test_256_leds_checksum_uses_both_bytes():
    # 256 LEDs: count field 255 = 0x00 0xFF, checksum 0x00 ^ 0xFF ^ 0x55 = 0xAA
    header = bytes([0x41, 0x64, 0x61, 0x00, 0xFF, 0xAA])
    # 257 LEDs: count 256 = 0x01 0x00, checksum 0x01 ^ 0x00 ^ 0x55 = 0x54
    header2 = bytes([0x41, 0x64, 0x61, 0x01, 0x00, 0x54])
    data, data2 = bytes(range(256)) * 3, bytes(257 * 3)
    d = adalight.AdalightDecoder()
    a, b = d.feed(header + data + header2 + data2)
    assert (a.leds, a.data, b.leds, b.data) == (256, data, 257, data2)


def test_garbage_before_magic_is_counted():
    stream = b"xyzAAd" + bytes([0x41, 0x64, 0x61, 0x00, 0x00, 0x55, 1, 2, 3])
    d = adalight.AdalightDecoder()
    (f,) = d.feed(stream)
    assert f.data == b"\x01\x02\x03" and d.dropped == 6 and d.bad_headers == 0


def test_bad_checksum_dropped_and_resync():
    bad = bytes([0x41, 0x64, 0x61, 0x00, 0x00, 0x54])  # checksum should be 0x55
    good = bytes([0x41, 0x64, 0x61, 0x00, 0x01, 0x54, 1, 2, 3, 4, 5, 6])  # 2 LEDs, 0x01^0x55
    d = adalight.AdalightDecoder()
    (f,) = d.feed(bad + good)
    assert (f.leds, f.data) == (2, bytes([1, 2, 3, 4, 5, 6]))
    assert d.bad_headers == 1 and d.dropped == 6


def test_magic_split_across_feeds():
    stream = bytes([0x41, 0x64, 0x61, 0x00, 0x00, 0x55, 9, 8, 7])
    d = adalight.AdalightDecoder()
    assert d.feed(b"\x00A") == [] and d.pending == 1 and d.dropped == 1
    assert d.feed(b"d") == [] and d.pending == 2
    (f,) = d.feed(stream[2:])
    assert f.data == b"\x09\x08\x07"


def test_max_leds_rejects_and_bounds_buffer():
    d = adalight.AdalightDecoder(max_leds=4)
    big = bytes([0x41, 0x64, 0x61, 0xFF, 0xFF, 0x55])  # 65536 LEDs, checksum right
    ok = bytes([0x41, 0x64, 0x61, 0x00, 0x03, 0x56]) + bytes(12)  # 4 LEDs
    (f,) = d.feed(big + ok)
    assert f.leds == 4 and d.bad_headers == 1 and d.dropped == 6
    assert d.max_buffer == 6 + 12


def _frame(pixels: bytes) -> bytes:
    n = len(pixels) // 3 - 1
    hi, lo = n >> 8, n & 0xFF
    return b"Ada" + bytes([hi, lo, hi ^ lo ^ 0x55]) + pixels




frames_st = st.lists(
    st.integers(1, 60).flatmap(lambda n: st.binary(min_size=3 * n, max_size=3 * n)), max_size=6
)


@settings(max_examples=200, deadline=None)
@given(frames=frames_st, cuts=st.lists(st.integers(0, 1200), max_size=20))
def test_same_frames_whatever_the_chunking(frames, cuts):
    d = adalight.AdalightDecoder()
    got = feed_chunked(d, b"".join(_frame(p) for p in frames), cuts)
    assert [f.data for f in got] == frames
    assert [f.leds for f in got] == [len(p) // 3 for p in frames]
    assert d.dropped == 0 and d.pending == 0


@settings(max_examples=300, deadline=None)
@given(
    garbage=st.binary(max_size=200).map(lambda b: b.replace(b"A", b"B")),
    frames=frames_st,
    cuts=st.lists(st.integers(0, 2000), max_size=20),
)
def test_frames_found_between_garbage_without_magic(garbage, frames, cuts):
    stream = garbage + b"".join(_frame(p) + garbage for p in frames)
    d = adalight.AdalightDecoder()
    got = feed_chunked(d, stream, cuts)
    assert [f.data for f in got] == frames
    assert d.dropped == len(garbage) * (len(frames) + 1)


@settings(max_examples=300, deadline=None)
@given(
    data=st.lists(st.sampled_from([b"Ada", b"A", b"d", b"\x00", b"\x55", b"\xff", b"x"]),
                  max_size=200).map(b"".join),
    cuts=st.lists(st.integers(0, 400), max_size=20),
    max_leds=st.sampled_from([1, 5, adalight.MAX_LEDS]),
)
def test_garbage_never_raises_and_chunking_does_not_matter(data, cuts, max_leds):
    whole = adalight.AdalightDecoder(max_leds)
    expected = whole.feed(data)
    d = adalight.AdalightDecoder(max_leds)
    got = feed_chunked(d, data, cuts)
    assert got == expected
    assert (d.dropped, d.pending) == (whole.dropped, whole.pending)
    assert d.bad_headers == whole.bad_headers
    assert d.dropped + d.pending + sum(6 + len(f.data) for f in got) == len(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=100), max_size=10))
def test_random_bytes_never_raise(chunks):
    d = adalight.AdalightDecoder(max_leds=8)
    for c in chunks:
        d.feed(c)
        assert d.pending <= d.max_buffer


@settings(max_examples=200, deadline=None)
@given(
    frames=frames_st,
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4),
    cuts=st.lists(st.integers(0, 1200), max_size=10),
)
def test_corrupted_stream_never_raises(frames, flips, cuts):
    stream = bytearray(b"".join(_frame(p) for p in frames))
    for where, value in flips:
        if stream:
            stream[where % len(stream)] = value
    whole = adalight.AdalightDecoder()
    expected = whole.feed(bytes(stream))
    d = adalight.AdalightDecoder()
    assert feed_chunked(d, bytes(stream), cuts) == expected
    assert d.dropped + d.pending + sum(6 + len(f.data) for f in expected) == len(stream)
