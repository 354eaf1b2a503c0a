"""The link model alone: UART pacing, latency, bit errors, byte drops, disconnect (no panel)."""
import numpy as np
import pytest

from latpanel.sim.link import NS, Link, LinkConfig


def test_unpaced_bytes_arrive_after_the_latency_only():
    link = Link(LinkConfig(latency_ns=1000))
    link.to_panel.put(b"abc", 0)
    assert link.to_panel.take(999) == b""
    assert link.to_panel.take(1000) == b"abc"


def test_paced_like_an_8n1_uart():
    baud = 115200
    link = Link(LinkConfig(baud=baud))
    data = bytes(range(1, 201))
    link.to_panel.put(data, 0)
    byte_ns = 10 * NS / baud
    assert link.to_panel.take(byte_ns - 1) == b""
    assert link.to_panel.take(byte_ns * 100 + 1) == data[:100]  # one byte per 10 bit times
    assert link.to_panel.take(byte_ns * 200 - 1) == data[100:199]
    assert link.to_panel.take(byte_ns * 200) == data[199:]
    # a second write waits for the line
    link.to_panel.put(b"x", 0)
    assert link.to_panel.next_arrival_ns() == pytest.approx(byte_ns * 201)


def test_bit_errors_are_seeded_and_counted():
    data = bytes(100_000)
    outs = []
    for _ in range(2):
        link = Link(LinkConfig(ber=1e-3, seed=7))
        link.to_panel.put(data, 0)
        outs.append(link.to_panel.take(1))
        assert 600 < link.to_panel.bits_flipped < 1000  # 800 expected
    assert outs[0] == outs[1] and len(outs[0]) == len(data)
    diff = np.unpackbits(np.frombuffer(outs[0], np.uint8)).sum()
    assert diff == link.to_panel.bits_flipped or diff < link.to_panel.bits_flipped  # a bit hit twice cancels
    other = Link(LinkConfig(ber=1e-3, seed=8))
    other.to_panel.put(data, 0)
    assert other.to_panel.take(1) != outs[0]


def test_dropped_bytes_leave_gaps_in_time_not_in_order():
    data = bytes(range(256)) * 40
    link = Link(LinkConfig(baud=1_000_000, drop=0.1, seed=3))
    link.to_panel.put(data, 0)
    got = link.to_panel.take(NS)
    assert 800 < link.to_panel.bytes_dropped < 1250
    assert len(got) == len(data) - link.to_panel.bytes_dropped
    # what arrives is a subsequence of what was sent
    it = iter(data)
    assert all(b in it for b in got)


def test_disconnect_loses_what_is_in_flight_and_what_is_sent():
    link = Link(LinkConfig(baud=9600))
    link.to_panel.put(b"hello", 0)
    link.disconnect()
    link.to_panel.put(b"lost", 10)
    assert link.to_panel.take(NS) == b""
    assert link.to_panel.bytes_lost == 9
    link.reconnect(2 * NS)
    link.to_panel.put(b"ok", 2 * NS)
    assert link.to_panel.take(3 * NS) == b"ok"


@pytest.mark.parametrize("kwargs", [dict(ber=2), dict(drop=-0.1), dict(baud=-1), dict(latency_ns=-5)])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        LinkConfig(**kwargs)
