"""What the bridge decoders' tests share: a datagram parser may only drop a packet (PacketError with a
cause), and a stream decoder is fed a stream cut at given places."""
from __future__ import annotations

from latpanel.bridge.errors import PacketError


def parse_or_drop(parse, datagram: bytes) -> None:
    """parse(datagram) either decodes or raises PacketError with a cause; anything else fails."""
    try:
        parse(datagram)
    except PacketError as err:
        assert err.cause and isinstance(err.cause, str)


def feed_chunked(decoder, stream: bytes, cuts) -> list:
    """What decoder.feed gives for stream cut at `cuts` (those inside it), its buffer within bound."""
    bounds = sorted({c for c in cuts if c < len(stream)} | {0, len(stream)})
    got = []
    for a, b in zip(bounds, bounds[1:]):
        got += decoder.feed(stream[a:b])
        assert decoder.pending <= decoder.max_buffer
    return got


def mutations(packet: bytes, flips, cut: int, extra: bytes) -> list[bytes]:
    """A valid packet with bytes overwritten ((offset, value) flips inside it), cut at `cut`, and
    with `extra` appended: what a fuzz test feeds a parser besides random bytes."""
    b = bytearray(packet)
    for at, value in flips:
        if at < len(b):
            b[at] = value
    return [bytes(b), bytes(b[:cut]), bytes(b) + extra]
