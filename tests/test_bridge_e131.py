"""latpanel.bridge.e131 (issue 16): E1.31 decoding checked against bytes we did not produce.

Expected bytes come from two places, neither of them our code:
  * packets captured from the `sacn` package (PyPI sacn 1.11.0, installed in a scratch venv, not
    the project's): `DataPacket(...).getBytes()`, `SyncPacket(...).getBytes()`,
    `UniverseDiscoveryPacket(...).getBytes()`, pasted below as hex;
  * packets written out field by field from ANSI E1.31-2016 Table 4-1 / 4-2 (`table_4_1`,
    `table_4_2` below: a transcription of the tables, octet offsets in the comments).
"""
from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge_helpers import mutations
from bridge_helpers import parse_or_drop as drop_only
from latpanel.bridge import e131
from latpanel.bridge.errors import PacketError

SETTINGS = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])

CID = bytes(range(0x10, 0x20))

# sacn 1.11.0: DataPacket(cid=tuple(range(0x10, 0x20)), sourceName="latpanel test ☀",
# universe=258, dmxData=(1, 2, 3, 4, 5, 250), priority=150, sequence=200, previewData=True,
# forceSync=True, sync_universe=7).getBytes() -- 638 bytes: sacn pads dmxData with zeros to 512
# slots, so the first 132 bytes are pasted and the 506 zero slots appended.
SACN_DATA = bytes.fromhex(
    "001000004153432d45312e3137000000726e0000000410111213141516171819"
    "1a1b1c1d1e1f7258000000026c617470616e656c207465737420e29880000000"
    "0000000000000000000000000000000000000000000000000000000000000000"
    "000000000000000000000000960007c8a00102720b02a1000000010201000102"
    "030405fa") + bytes(506)
# sacn 1.11.0: SyncPacket(cid=tuple(range(0x10, 0x20)), syncAddr=7, sequence=42).getBytes()
SACN_SYNC = bytes.fromhex(
    "001000004153432d45312e3137000000702100000008101112131415161718191a1b1c1d1e1f"
    "700b000000012a00070000")
# sacn 1.11.0: UniverseDiscoveryPacket(cid=tuple(range(0x10, 0x20)), sourceName="disc",
# universes=(1, 2, 258)).getBytes()
SACN_DISCOVERY = bytes.fromhex(
    "001000004153432d45312e3137000000706e00000008101112131415161718191a1b1c1d1e1f"
    "70580000000264697363" + "00" * 60 + "00000000"
    "700e000000010000000100020102")


def table_4_1(*, cid=CID, name=b"src", priority=100, sync=0, sequence=0, options=0, universe=1,
              start_code=0, slots=b"\x01\x02\x03") -> bytes:
    """An E1.31 Data Packet, E1.31-2016 Table 4-1, field by field."""
    n = len(slots)
    return b"".join([
        b"\x00\x10",                                    # 0-1    Preamble Size 0x0010
        b"\x00\x00",                                    # 2-3    Post-amble Size 0x0000
        b"\x41\x53\x43\x2d\x45\x31\x2e\x31\x37\x00\x00\x00",  # 4-15 "ASC-E1.17\0\0\0"
        struct.pack(">H", 0x7000 | (110 + n)),          # 16-17  Flags & Length (638 - 16 at 512)
        b"\x00\x00\x00\x04",                            # 18-21  VECTOR_ROOT_E131_DATA
        cid,                                            # 22-37  CID
        struct.pack(">H", 0x7000 | (88 + n)),           # 38-39  Flags & Length (638 - 38 at 512)
        b"\x00\x00\x00\x02",                            # 40-43  VECTOR_E131_DATA_PACKET
        name.ljust(64, b"\x00"),                        # 44-107 Source Name
        bytes([priority]),                              # 108    Priority
        struct.pack(">H", sync),                        # 109-110 Synchronization Address
        bytes([sequence]),                              # 111    Sequence Number
        bytes([options]),                               # 112    Options
        struct.pack(">H", universe),                    # 113-114 Universe
        struct.pack(">H", 0x7000 | (11 + n)),           # 115-116 Flags & Length (638 - 115)
        b"\x02",                                        # 117    VECTOR_DMP_SET_PROPERTY
        b"\xa1",                                        # 118    Address Type & Data Type
        b"\x00\x00",                                    # 119-120 First Property Address
        b"\x00\x01",                                    # 121-122 Address Increment
        struct.pack(">H", 1 + n),                       # 123-124 Property value count
        bytes([start_code]),                            # 125    START Code
        slots,                                          # 126-637 Property values (slots)
    ])


def table_4_2(*, cid=CID, sequence=0, sync=1) -> bytes:
    """An E1.31 Synchronization Packet, E1.31-2016 Table 4-2."""
    return b"".join([
        b"\x00\x10", b"\x00\x00",                       # 0-3    Preamble / Post-amble Size
        b"ASC-E1.17\x00\x00\x00",                       # 4-15   ACN Packet Identifier
        b"\x70\x21",                                    # 16-17  Flags & Length (49 - 16 = 33)
        b"\x00\x00\x00\x08",                            # 18-21  VECTOR_ROOT_E131_EXTENDED
        cid,                                            # 22-37  CID
        b"\x70\x0b",                                    # 38-39  Flags & Length (49 - 38 = 11)
        b"\x00\x00\x00\x01",                            # 40-43  VECTOR_E131_EXTENDED_SYNCHRONIZATION
        bytes([sequence]),                              # 44     Sequence Number
        struct.pack(">H", sync),                        # 45-46  Synchronization Address
        b"\x00\x00",                                    # 47-48  Reserved
    ])


def cause(datagram: bytes) -> str:
    with pytest.raises(PacketError) as err:
        e131.parse(datagram)
    return err.value.cause


def with_bytes(packet: bytes, offset: int, value: bytes) -> bytes:
    return packet[:offset] + value + packet[offset + len(value):]


# --- packets from the sacn package ---

def test_sacn_data_packet():
    p = e131.parse(SACN_DATA)
    assert isinstance(p, e131.DataPacket)
    assert p.cid == CID
    assert p.source_name == "latpanel test ☀"
    assert (p.priority, p.sync_address, p.sequence, p.universe) == (150, 7, 200, 258)
    assert (p.preview_data, p.stream_terminated, p.force_synchronization) == (True, False, True)
    assert p.start_code == 0
    assert p.data == bytes([1, 2, 3, 4, 5, 250]) + bytes(506)


def test_sacn_sync_packet():
    assert e131.parse(SACN_SYNC) == e131.SyncPacket(cid=CID, sequence=42, sync_address=7)


def test_sacn_discovery_packet_is_its_own_cause():
    assert len(SACN_DISCOVERY) == 126
    assert cause(SACN_DISCOVERY) == "discovery"


def test_table_transcriptions_agree_with_sacn():
    """The hand transcription of Table 4-1 gives sacn's bytes for the same fields."""
    ours = table_4_1(name="latpanel test ☀".encode(), priority=150, sync=7, sequence=200,
                     options=0xA0, universe=258, slots=bytes([1, 2, 3, 4, 5, 250]) + bytes(506))
    assert ours == SACN_DATA
    assert table_4_2(sequence=42, sync=7) == SACN_SYNC


# --- packets from the tables ---

def test_minimal_data_packet_start_code_only():
    p = e131.parse(table_4_1(slots=b"", start_code=0xDD, options=0x40))
    assert p.data == b"" and p.start_code == 0xDD and p.stream_terminated
    assert not p.preview_data and not p.force_synchronization


def test_full_universe_and_limits():
    slots = bytes(range(256)) * 2
    p = e131.parse(table_4_1(slots=slots, universe=63999, priority=200, sync=63999))
    assert p.data == slots and p.universe == 63999 and p.priority == 200
    assert len(table_4_1(slots=slots)) == 638


def test_source_name_stops_at_nul_and_survives_bad_utf8():
    assert e131.parse(table_4_1(name=b"abc\x00junk")).source_name == "abc"
    assert e131.parse(table_4_1(name=b"x" * 64)).source_name == "x" * 64
    assert e131.parse(table_4_1(name=b"\xff\xfe")).source_name == "\ufffd\ufffd"


@pytest.mark.parametrize("mutate, expected", [
    (lambda p: p[:125], "short"),
    (lambda p: p[:40], "short"),
    (lambda p: b"", "short"),
    (lambda p: with_bytes(p, 0, b"\x00\x11"), "bad_preamble"),
    (lambda p: with_bytes(p, 2, b"\x00\x01"), "bad_preamble"),
    (lambda p: with_bytes(p, 4, b"ASC-E1.18"), "bad_identifier"),
    (lambda p: with_bytes(p, 16, b"\x60\x71"), "bad_length"),       # flags 0x6
    # 4 slots: root length 114 (0x72), framing 92 (0x5c), DMP 15 (0x0f), count 5.
    (lambda p: with_bytes(p, 16, b"\x70\x71"), "bad_length"),       # root length one short
    (lambda p: with_bytes(p, 16, b"\x70\x73"), "short"),            # says more than arrived
    (lambda p: with_bytes(p, 38, b"\x70\x5b"), "bad_length"),
    (lambda p: with_bytes(p, 38, b"\x70\x5d"), "short"),
    (lambda p: with_bytes(p, 115, b"\x70\x0e"), "bad_length"),
    (lambda p: with_bytes(p, 115, b"\x70\x10"), "short"),
    (lambda p: with_bytes(p, 123, b"\x00\x04"), "bad_length"),      # property value count
    (lambda p: with_bytes(p, 123, b"\x00\x06"), "bad_length"),
    (lambda p: with_bytes(p, 18, b"\x00\x00\x00\x05"), "bad_vector"),
    (lambda p: with_bytes(p, 40, b"\x00\x00\x00\x03"), "bad_vector"),
    (lambda p: with_bytes(p, 117, b"\x03"), "bad_vector"),
    (lambda p: with_bytes(p, 118, b"\xa2"), "bad_dmp"),
    (lambda p: with_bytes(p, 119, b"\x00\x01"), "bad_dmp"),
    (lambda p: with_bytes(p, 121, b"\x00\x02"), "bad_dmp"),
    (lambda p: with_bytes(p, 113, b"\x00\x00"), "bad_universe"),
    (lambda p: with_bytes(p, 113, struct.pack(">H", 64000)), "bad_universe"),
    (lambda p: with_bytes(p, 109, struct.pack(">H", 64000)), "bad_sync_address"),
    (lambda p: with_bytes(p, 108, b"\xc9"), "bad_priority"),
])
def test_data_packet_errors(mutate, expected):
    packet = table_4_1(slots=b"\x01\x02\x03\x04")
    e131.parse(packet)
    assert cause(mutate(packet)) == expected


def test_lengths_consistent_but_too_long():
    # 513 slots: every length field agrees with the datagram, which is one slot too many.
    assert cause(table_4_1(slots=bytes(513))) == "bad_length"


def test_trailing_byte_is_a_length_error():
    assert cause(table_4_1() + b"\x00") == "bad_length"


@pytest.mark.parametrize("mutate, expected", [
    (lambda p: p[:48], "short"),
    (lambda p: with_bytes(p, 45, b"\x00\x00"), "bad_sync_address"),
    (lambda p: with_bytes(p, 45, struct.pack(">H", 64000)), "bad_sync_address"),
    (lambda p: with_bytes(p, 38, b"\x70\x0c"), "short"),
    (lambda p: with_bytes(p, 38, b"\x70\x0a"), "bad_length"),
    (lambda p: with_bytes(p, 40, b"\x00\x00\x00\x07"), "bad_vector"),
    (lambda p: with_bytes(p, 18, b"\x00\x00\x00\x04"), "bad_vector"),  # data root, sync framing
])
def test_sync_packet_errors(mutate, expected):
    packet = table_4_2(sequence=3, sync=9)
    assert e131.parse(packet) == e131.SyncPacket(cid=CID, sequence=3, sync_address=9)
    assert cause(mutate(packet)) == expected


def test_sync_packet_reserved_octets_ignored():
    assert e131.parse(with_bytes(table_4_2(), 47, b"\xff\xff")).sync_address == 1


def test_sync_packet_too_long():
    # Root and framing lengths agree with a 50-octet datagram, one more than Table 4-2's 49.
    long = with_bytes(with_bytes(table_4_2(), 16, b"\x70\x22"), 38, b"\x70\x0c") + b"\x00"
    assert cause(long) == "bad_length"


# --- multicast addressing (9.3.1, Table 9-1) ---

@pytest.mark.parametrize("universe, group", [
    (1, "239.255.0.1"), (255, "239.255.0.255"), (256, "239.255.1.0"), (258, "239.255.1.2"),
    (63999, "239.255.249.255"),
])
def test_multicast_group(universe, group):
    assert e131.multicast_group(universe) == group


@pytest.mark.parametrize("universe", [0, 64000, 65535, -1])
def test_multicast_group_range(universe):
    with pytest.raises(ValueError):
        e131.multicast_group(universe)


# --- sequence numbers (6.7.2) ---

@pytest.mark.parametrize("last, new, dropped", [
    (10, 10, True),          # repeat: diff 0
    (10, 9, True),           # diff -1
    (10, 247, True),         # 247 - 10 = -19 (mod 256)
    (10, 246, False),        # -20: accepted (a restarted or far-off source)
    (10, 11, False),
    (255, 0, False),         # wrap-around forward
    (0, 255, True),          # wrap-around backward: -1
    (5, 250, True),          # -11
    (100, 228, False),       # +128 is -128 as a signed byte: outside (-20, 0]
])
def test_sequence_rule(last, new, dropped):
    assert e131.sequence_is_old(last, new) is dropped


@given(st.integers(0, 255), st.integers(0, 255))
@SETTINGS
def test_sequence_rule_reference(last, new):
    # The standard's wording: (new - last) as signed 8-bit; 0 and -1..-19 are dropped, that is
    # the residues 0 and 237..255 modulo 256.
    residue = (new - last) % 256
    assert e131.sequence_is_old(last, new) is (residue == 0 or residue >= 237)


def test_sequence_filter_per_source_and_universe():
    f = e131.SequenceFilter()
    other = bytes(16)
    assert f.accept(CID, 1, 50)
    assert not f.accept(CID, 1, 50)
    assert f.accept(CID, 2, 50)              # another universe
    assert f.accept(other, 1, 50)            # another source
    assert not f.accept(CID, 1, 45)
    assert f.accept(CID, 1, 51)
    assert not f.accept(CID, 1, 50)          # dropped packets do not move the last sequence
    assert f.accept(CID, 1, 52)
    f.forget(CID, 1)
    assert f.accept(CID, 1, 40)              # first packet again


def test_sequence_filter_evicts_least_recent():
    f = e131.SequenceFilter(max_keys=2)
    assert f.accept(CID, 1, 5) and f.accept(CID, 2, 5)
    assert not f.accept(CID, 1, 5)           # touches universe 1: universe 2 is now the oldest
    assert f.accept(CID, 3, 5)
    assert len(f) == 2
    assert f.accept(CID, 2, 5)               # forgotten, so accepted as a first packet
    assert not f.accept(CID, 3, 5)
    with pytest.raises(ValueError):
        e131.SequenceFilter(max_keys=0)


@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 255)), max_size=60))
@SETTINGS
def test_sequence_filter_bounded(stream):
    f = e131.SequenceFilter(max_keys=3)
    for universe, seq in stream:
        f.accept(CID, universe + 1, seq)
        assert len(f) <= 3


# --- fuzz ---

valid_packets = st.one_of(
    st.builds(lambda s, u, p, q, o: table_4_1(slots=s, universe=u, priority=p, sequence=q,
                                              options=o),
              st.binary(max_size=512), st.integers(1, 63999), st.integers(0, 200),
              st.integers(0, 255), st.integers(0, 255)),
    st.builds(lambda q, s: table_4_2(sequence=q, sync=s), st.integers(0, 255),
              st.integers(1, 63999)),
    st.just(SACN_DATA), st.just(SACN_SYNC), st.just(SACN_DISCOVERY))


def parse_or_drop(datagram: bytes) -> None:
    drop_only(e131.parse, datagram)


@given(st.binary(max_size=700))
@SETTINGS
def test_random_bytes_only_packet_errors(datagram):
    parse_or_drop(datagram)


@given(st.binary(max_size=700))
@SETTINGS
def test_random_bytes_behind_a_valid_root_layer(tail):
    parse_or_drop(SACN_DATA[:38] + tail)
    parse_or_drop(SACN_SYNC[:44] + tail)


@given(valid_packets, st.lists(st.tuples(st.integers(0, 700), st.integers(0, 255)), max_size=4),
       st.integers(0, 700), st.binary(max_size=3))
@SETTINGS
def test_mutated_packets_only_packet_errors(packet, flips, cut, extra):
    for mutated in mutations(packet, flips, cut, extra):
        parse_or_drop(mutated)


@given(st.binary(min_size=16, max_size=16), st.binary(max_size=63).filter(lambda n: b"\0" not in n),
       st.integers(0, 200), st.integers(0, 63999), st.integers(0, 255), st.integers(0, 255),
       st.integers(1, 63999), st.integers(0, 255), st.binary(max_size=512))
@SETTINGS
def test_data_packet_round_trip(cid, name, priority, sync, sequence, options, universe,
                                start_code, slots):
    p = e131.parse(table_4_1(cid=cid, name=name, priority=priority, sync=sync, sequence=sequence,
                             options=options, universe=universe, start_code=start_code,
                             slots=slots))
    assert p == e131.DataPacket(
        cid=cid, source_name=name.decode("utf-8", "replace"), priority=priority,
        sync_address=sync, sequence=sequence, preview_data=bool(options & 0x80),
        stream_terminated=bool(options & 0x40), force_synchronization=bool(options & 0x20),
        universe=universe, start_code=start_code, data=slots)


@given(st.binary(min_size=16, max_size=16), st.integers(0, 255), st.integers(1, 63999))
@SETTINGS
def test_sync_packet_round_trip(cid, sequence, sync):
    assert e131.parse(table_4_2(cid=cid, sequence=sequence, sync=sync)) == e131.SyncPacket(
        cid=cid, sequence=sequence, sync_address=sync)


def test_packets_are_frozen():
    p = e131.parse(SACN_SYNC)
    with pytest.raises(AttributeError):
        p.sequence = 1
