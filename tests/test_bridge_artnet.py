"""latpanel.bridge.artnet (issue 16): Art-Net 4 decoding and ArtPollReply, checked against bytes
we did not produce.

Expected bytes come from:
  * the `stupidArtnet` package (PyPI stupidartnet 1.6.0, in a scratch venv, not the project's):
    the ArtDmx header + buffer its `show()` sends and the header `send_artsync()` sends, pasted as
    hex (captured from `make_artdmx_header()` / `make_artsync_header()`);
  * packets written out field by field from the Art-Net 4 specification's packet tables
    (ArtPoll, ArtDmx, ArtPollReply), offsets in the comments. stupidArtnet has no ArtPoll or
    ArtPollReply, so those two rest on the transcription alone.
"""
from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge_helpers import mutations
from bridge_helpers import parse_or_drop as drop_only
from latpanel.bridge import artnet
from latpanel.bridge.errors import PacketError

SETTINGS = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])

# stupidartnet 1.6.0: StupidArtnet("127.0.0.1", packet_size=6, artsync=True),
# set_simplified(False), set_net(3), set_subnet(5), set_universe(9),
# set(bytearray([10, 20, 30, 40, 50, 60])); packet_header + buffer (what show() sends).
STUPID_ARTDMX = bytes.fromhex("4172742d4e6574000050000e0000590300060a141e28323c")
# stupidartnet 1.6.0: the same object's artsync_header (what send_artsync() sends).
STUPID_ARTSYNC = bytes.fromhex("4172742d4e6574000052000e0000")


def art_dmx(*, sequence=1, physical=0, sub_uni=0, net=0, data=b"\x00\x00", length=None) -> bytes:
    """ArtDmx, Art-Net 4 (OpDmx 0x5000), field by field."""
    return b"".join([
        b"Art-Net\x00",                                 # 0-7   ID
        b"\x00\x50",                                    # 8-9   OpCode 0x5000, low byte first
        b"\x00\x0e",                                    # 10-11 ProtVerHi, ProtVerLo = 14
        bytes([sequence]),                              # 12    Sequence
        bytes([physical]),                              # 13    Physical
        bytes([sub_uni]),                               # 14    SubUni (Port-Address bits 7-0)
        bytes([net]),                                   # 15    Net (Port-Address bits 14-8)
        struct.pack(">H", len(data) if length is None else length),  # 16-17 LengthHi, Length
        data,                                           # 18..  Data
    ])


def art_poll(*, flags=0, priority=0, version=14, targets=None) -> bytes:
    """ArtPoll, Art-Net 4 (OpPoll 0x2000): the 14-byte form, or with the Art-Net 4 fields."""
    packet = b"".join([
        b"Art-Net\x00",                                 # 0-7   ID
        b"\x00\x20",                                    # 8-9   OpCode 0x2000, low byte first
        struct.pack(">H", version),                     # 10-11 ProtVerHi, ProtVerLo
        bytes([flags]),                                 # 12    Flags
        bytes([priority]),                              # 13    DiagPriority
    ])
    if targets is not None:
        top, bottom = targets
        packet += struct.pack(">HH", top, bottom)       # 14-17 TargetPortAddressTop/Bottom Hi,Lo
        packet += b"\x00\x00\x00\x00"                   # 18-21 EstaManHi/Lo, OemHi/Lo
    return packet


def cause(datagram: bytes) -> str:
    with pytest.raises(PacketError) as err:
        artnet.parse(datagram)
    return err.value.cause


# --- stupidArtnet's packets ---

def test_stupidartnet_artdmx():
    p = artnet.parse(STUPID_ARTDMX)
    assert p == artnet.ArtDmx(sequence=0, physical=0, port_address=(3 << 8) | (5 << 4) | 9,
                              data=bytes([10, 20, 30, 40, 50, 60]))
    assert art_dmx(sequence=0, sub_uni=0x59, net=3, data=bytes([10, 20, 30, 40, 50, 60])) \
        == STUPID_ARTDMX


def test_stupidartnet_artsync():
    assert artnet.parse(STUPID_ARTSYNC) == artnet.ArtSync()


# --- ArtDmx ---

def test_artdmx_fields():
    data = bytes(range(256)) * 2
    p = artnet.parse(art_dmx(sequence=200, physical=3, sub_uni=0xFF, net=0x7F, data=data))
    assert (p.sequence, p.physical, p.port_address, p.data) == (200, 3, 0x7FFF, data)
    assert artnet.parse(art_dmx(data=b"\x01\x02")).data == b"\x01\x02"


@pytest.mark.parametrize("packet, expected", [
    (art_dmx(data=b"\x01\x02\x03"), "bad_length"),                       # odd
    (art_dmx(data=b""), "bad_length"),                                   # below 2
    (art_dmx(data=bytes(514)), "bad_length"),                            # above 512
    (art_dmx(data=bytes(4), length=6), "short"),                         # truncated
    (art_dmx(data=bytes(6), length=4), "bad_length"),                    # trailing bytes
    (art_dmx(net=0x80), "bad_port_address"),
    (art_dmx()[:17], "short"),
    (b"Art-Net\x00\x00\x50\x00\x0d" + art_dmx()[12:], "bad_version"),    # ProtVer 13
    (b"Art-Net\x01" + art_dmx()[8:], "bad_identifier"),
    (b"Art-Nex\x00" + art_dmx()[8:], "bad_identifier"),
    (b"Art-Net\x00\x00\x50\x00", "short"),
    (b"", "short"),
])
def test_artdmx_errors(packet, expected):
    assert cause(packet) == expected


def test_version_above_14_accepted():
    packet = art_dmx()
    assert artnet.parse(packet[:10] + b"\x01\x00" + packet[12:]).port_address == 0


# --- ArtSync, ArtPoll, others ---

def test_artsync_short_and_version():
    assert cause(STUPID_ARTSYNC[:13]) == "short"
    assert cause(STUPID_ARTSYNC[:10] + b"\x00\x0d" + STUPID_ARTSYNC[12:]) == "bad_version"


def test_artpoll_short_form():
    assert artnet.parse(art_poll(flags=0x06, priority=0x10)) == artnet.ArtPoll(
        flags=0x06, priority=0x10)
    assert cause(art_poll()[:13]) == "short"
    assert cause(art_poll(version=13)) == "bad_version"


def test_artpoll_targeted():
    p = artnet.parse(art_poll(flags=artnet.POLL_FLAG_TARGETED, priority=0x80,
                              targets=(0x0120, 0x0100)))
    assert (p.target_top, p.target_bottom) == (0x0120, 0x0100)
    assert p.targets(0x0100) and p.targets(0x0120) and not p.targets(0x0121)
    untargeted = artnet.parse(art_poll(targets=(0, 0)))
    assert untargeted.targets(0x7FFF)
    assert artnet.parse(art_poll()).targets(5)


@pytest.mark.parametrize("opcode", [0x2100, 0x5100, 0x9700, 0x0000, 0x0050])
def test_other_opcodes(opcode):
    packet = b"Art-Net\x00" + struct.pack("<H", opcode) + bytes(20)
    assert cause(packet) == "unsupported_opcode"


def test_own_poll_reply_is_not_parsed():
    reply = artnet.poll_reply("10.0.0.5", "n", "node", [1])
    assert cause(reply) == "unsupported_opcode"


# --- ArtPollReply ---

def expected_reply(ip, short, long, net, sub, swout, mac, bind) -> bytes:
    """ArtPollReply (OpPollReply 0x2100), Art-Net 4, field by field: what poll_reply is to
    produce for outputs `swout` (low nibbles). The offsets also agree with an independent
    implementation's packed layout (hideakitai/ArtNet, Artnet/ArtPollReply.h: mac at 201,
    bind_ip 207, bind_index 211, status_2 212, 239 bytes in all)."""
    n = len(swout)
    return b"".join([
        b"Art-Net\x00",                                 # 0-7     ID
        b"\x00\x21",                                    # 8-9     OpCode 0x2100, low byte first
        bytes(ip),                                      # 10-13   IP Address
        b"\x36\x19",                                    # 14-15   Port 0x1936, low byte first
        b"\x00\x00",                                    # 16-17   VersInfoH, VersInfoL
        bytes([net]),                                   # 18      NetSwitch
        bytes([sub]),                                   # 19      SubSwitch
        b"\x00\xff",                                    # 20-21   OemHi, Oem (OemUnknown)
        b"\x00",                                        # 22      UbeaVersion
        b"\x00",                                        # 23      Status1
        b"\x00\x00",                                    # 24-25   EstaManLo, EstaManHi
        short.ljust(18, b"\x00"),                       # 26-43   PortName
        long.ljust(64, b"\x00"),                        # 44-107  LongName
        b"#0001 [0000] OK".ljust(64, b"\x00"),          # 108-171 NodeReport
        struct.pack(">H", n),                           # 172-173 NumPortsHi, NumPortsLo
        (b"\x80" * n).ljust(4, b"\x00"),                # 174-177 PortTypes: Art-Net -> DMX512
        bytes(4),                                       # 178-181 GoodInput
        bytes(4),                                       # 182-185 GoodOutputA
        bytes(4),                                       # 186-189 SwIn
        bytes(swout).ljust(4, b"\x00"),                 # 190-193 SwOut
        b"\x00",                                        # 194     AcnPriority
        b"\x00",                                        # 195     SwMacro
        b"\x00",                                        # 196     SwRemote
        bytes(3),                                       # 197-199 Spare
        b"\x00",                                        # 200     Style: StNode
        bytes(mac),                                     # 201-206 MAC Hi .. Lo
        bytes(ip),                                      # 207-210 BindIp
        bytes([bind]),                                  # 211     BindIndex
        b"\x08",                                        # 212     Status2: 15-bit Port-Address
        bytes(4),                                       # 213-216 GoodOutputB
        b"\x00",                                        # 217     Status3
        bytes(6),                                       # 218-223 DefaultRespUID
        b"\x00\x00",                                    # 224-225 UserHi, UserLo
        b"\x00\x00",                                    # 226-227 RefreshRateHi, Lo
        bytes(11),                                      # 228-238 BackgroundQueuePolicy, Filler
    ])


MAC = bytes([0x02, 0x00, 0x00, 0xAA, 0xBB, 0xCC])


def test_poll_reply_layout():
    got = artnet.poll_reply("10.0.0.5", "latpanel", "latpanel bridge", [0x359, 0x35A], MAC)
    want = expected_reply([10, 0, 0, 5], b"latpanel", b"latpanel bridge", 3, 5, [9, 10], MAC, 1)
    assert len(want) == 239
    assert got == want


def test_poll_reply_names_truncated_and_terminated():
    got = artnet.poll_reply("192.168.1.2", "s" * 40, "l" * 100, [0], bind_index=7)
    assert got[26:44] == b"s" * 17 + b"\x00"
    assert got[44:108] == b"l" * 63 + b"\x00"
    assert got[10:14] == got[207:211] == bytes([192, 168, 1, 2])
    assert got[211] == 7


@pytest.mark.parametrize("ports", [[], [1, 2, 3, 4, 5], [0x10, 0x20], [0x8000], [-1]])
def test_poll_reply_rejects(ports):
    with pytest.raises(ValueError):
        artnet.poll_reply("10.0.0.1", "a", "b", ports)


def test_poll_reply_rejects_bad_mac_and_ip():
    with pytest.raises(ValueError):
        artnet.poll_reply("10.0.0.1", "a", "b", [1], mac=bytes(5))
    with pytest.raises(ValueError):
        artnet.poll_reply("10.0.0.256", "a", "b", [1])


def reply_ports(reply: bytes) -> list[int]:
    """The Port-Addresses an ArtPollReply announces, read as a console reads them."""
    n = struct.unpack(">H", reply[172:174])[0]
    return [(reply[18] << 8) | (reply[19] << 4) | (reply[190 + i] & 0x0F) for i in range(n)
            if reply[174 + i] & 0x80]


def test_poll_replies_bind_index():
    replies = artnet.poll_replies("10.0.0.5", "lp", "latpanel", [0, 1, 2, 3, 4, 5, 0x100, 1])
    assert [r[211] for r in replies] == [1, 2, 3]
    assert [reply_ports(r) for r in replies] == [[0, 1, 2, 3], [4, 5], [0x100]]
    with pytest.raises(ValueError):
        artnet.poll_replies("10.0.0.5", "lp", "latpanel", [])


@given(st.lists(st.integers(0, 0x7FFF), min_size=1, max_size=40))
@SETTINGS
def test_poll_replies_announce_every_port_once(ports):
    replies = artnet.poll_replies("10.1.2.3", "lp", "latpanel", ports)
    announced = [pa for r in replies for pa in reply_ports(r)]
    assert sorted(announced) == sorted(set(ports))
    assert [r[211] for r in replies] == list(range(1, len(replies) + 1))
    assert all(len(r) == 239 and r[:10] == b"Art-Net\x00\x00\x21" for r in replies)


# --- fuzz ---

valid_packets = st.one_of(
    st.builds(lambda q, p, s, n, d: art_dmx(sequence=q, physical=p, sub_uni=s, net=n, data=d),
              st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.integers(0, 127),
              st.binary(min_size=1, max_size=256).map(lambda d: d * 2)),
    st.builds(lambda f, p: art_poll(flags=f, priority=p), st.integers(0, 255),
              st.integers(0, 255)),
    st.just(STUPID_ARTDMX), st.just(STUPID_ARTSYNC))


def parse_or_drop(datagram: bytes) -> None:
    drop_only(artnet.parse, datagram)


@given(st.binary(max_size=600))
@SETTINGS
def test_random_bytes_only_packet_errors(datagram):
    parse_or_drop(datagram)
    parse_or_drop(b"Art-Net\x00" + datagram)
    parse_or_drop(b"Art-Net\x00\x00\x50\x00\x0e" + datagram)


@given(valid_packets, st.lists(st.tuples(st.integers(0, 600), st.integers(0, 255)), max_size=4),
       st.integers(0, 600), st.binary(max_size=3))
@SETTINGS
def test_mutated_packets_only_packet_errors(packet, flips, cut, extra):
    for mutated in mutations(packet, flips, cut, extra):
        parse_or_drop(mutated)


@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 0x7FFF),
       st.binary(min_size=1, max_size=256).map(lambda d: d * 2))
@SETTINGS
def test_artdmx_round_trip(sequence, physical, port_address, data):
    packet = art_dmx(sequence=sequence, physical=physical, sub_uni=port_address & 0xFF,
                     net=port_address >> 8, data=data)
    assert artnet.parse(packet) == artnet.ArtDmx(sequence=sequence, physical=physical,
                                                 port_address=port_address, data=data)


@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
@SETTINGS
def test_artpoll_round_trip(flags, priority, top, bottom):
    assert artnet.parse(art_poll(flags=flags, priority=priority, targets=(top, bottom))) == \
        artnet.ArtPoll(flags=flags, priority=priority, target_top=top, target_bottom=bottom)
