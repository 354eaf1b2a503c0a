"""Art-Net datagrams, after Artistic Licence's "Art-Net 4" specification: a pure decoder for what a
node receives (ArtDmx, ArtSync, ArtPoll) and an encoder for what it answers (ArtPollReply). No
sockets: the bridge sends the replies to UDP port 0x1936 (6454).

`parse(datagram)` returns ArtDmx, ArtSync or ArtPoll, or raises PacketError. Causes: "short",
"bad_identifier" (not "Art-Net\\0"), "bad_version" (ProtVer < 14), "bad_length" (ArtDmx Length
odd, outside 2-512 or not the datagram's), "bad_port_address" (Net bit 7 set) and
"unsupported_opcode" (any other OpCode, ArtPollReply from other nodes included).

Field offsets are those of the spec's packet tables; OpCodes are sent low byte first, ProtVer and
ArtDmx Length high byte first.
"""
from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from .errors import PacketError

ID = b"Art-Net\x00"                 # offset 0-7, every packet
PORT = 0x1936                       # UDP port 6454
OP_POLL = 0x2000                    # OpPoll
OP_POLL_REPLY = 0x2100              # OpPollReply
OP_DMX = 0x5000                     # OpDmx (a.k.a. OpOutput)
OP_SYNC = 0x5200                    # OpSync
PROTOCOL_VERSION = 14               # ProtVerHi/Lo, offsets 10-11: receivers ignore < 14

ARTDMX_HEADER = 18                  # ArtDmx: Data[] starts at offset 18
ARTSYNC_SIZE = 14                   # ArtSync: ID, OpCode, ProtVer, Aux1 (12), Aux2 (13)
ARTPOLL_MIN = 14                    # ArtPoll: ..., Flags (12), DiagPriority (13); later fields optional
POLL_REPLY_SIZE = 239               # ArtPollReply, Art-Net 4: offsets 0-238 (Filler to the end)
MAX_PORTS_PER_REPLY = 4             # NumPorts / PortTypes[4] / SwOut[4]

# ArtPoll Flags (offset 12)
POLL_FLAG_REPLY_ON_CHANGE = 0x02    # bit 1: send ArtPollReply whenever node conditions change
POLL_FLAG_DIAGNOSTICS = 0x04        # bit 2: send me diagnostics messages
POLL_FLAG_DIAG_UNICAST = 0x08       # bit 3: diagnostics unicast (else broadcast)
POLL_FLAG_VLC_DISABLE = 0x10        # bit 4
POLL_FLAG_TARGETED = 0x20           # bit 5: reply only if a port is in TargetPortAddress Bottom..Top


@dataclass(frozen=True)
class ArtDmx:
    """OpDmx 0x5000."""

    sequence: int                   # offset 12, 0 = sequencing disabled, else 1-255
    physical: int                   # offset 13, the sender's physical input port (informative)
    port_address: int               # 15 bits: Net (offset 15, bits 14-8) | SubUni (offset 14)
    data: bytes                     # offset 18.., Length (offsets 16-17) bytes, even, 2-512


@dataclass(frozen=True)
class ArtSync:
    """OpSync 0x5200: present the ArtDmx received since the last one (Aux1/Aux2 ignored)."""


@dataclass(frozen=True)
class ArtPoll:
    """OpPoll 0x2000."""

    flags: int                      # offset 12, the POLL_FLAG_* bits
    priority: int                   # offset 13, DiagPriority: lowest diagnostics priority wanted
    target_top: int | None = None   # offsets 14-15 (Hi first), Art-Net 4, None in a short ArtPoll
    target_bottom: int | None = None  # offsets 16-17

    def targets(self, port_address: int) -> bool:
        """Whether this poll asks for a reply about `port_address` (Flags bit 5, Targeted Mode)."""
        if not self.flags & POLL_FLAG_TARGETED or self.target_top is None:
            return True
        return self.target_bottom <= port_address <= self.target_top


def parse(datagram: bytes) -> ArtDmx | ArtSync | ArtPoll:
    """Decode one Art-Net datagram, or raise PacketError naming why it is dropped."""
    b = bytes(datagram)
    if len(b) < 10:
        raise PacketError("short", f"{len(b)} bytes, an Art-Net packet has at least 10")
    if b[:8] != ID:
        raise PacketError("bad_identifier", f"ID is {b[:8]!r}, not b'Art-Net\\x00'")
    opcode = b[8] | (b[9] << 8)                         # offsets 8-9, low byte first
    if opcode not in (OP_DMX, OP_SYNC, OP_POLL):
        # ArtPollReply has no ProtVer (offset 10 is its IP address): decide on the OpCode first.
        raise PacketError("unsupported_opcode", f"OpCode 0x{opcode:04x}")
    if len(b) < 12:
        raise PacketError("short", f"{len(b)} bytes, no ProtVer")
    version = (b[10] << 8) | b[11]                      # offsets 10-11, high byte first
    if version < PROTOCOL_VERSION:
        raise PacketError("bad_version", f"ProtVer {version}, below 14")
    if opcode == OP_DMX:
        return _art_dmx(b)
    if opcode == OP_SYNC:
        if len(b) < ARTSYNC_SIZE:
            raise PacketError("short", f"{len(b)} bytes, an ArtSync has 14")
        return ArtSync()
    if len(b) < ARTPOLL_MIN:
        raise PacketError("short", f"{len(b)} bytes, an ArtPoll has at least 14")
    if len(b) >= 18:
        return ArtPoll(flags=b[12], priority=b[13], target_top=(b[14] << 8) | b[15],
                       target_bottom=(b[16] << 8) | b[17])
    return ArtPoll(flags=b[12], priority=b[13])


def _art_dmx(b: bytes) -> ArtDmx:
    if len(b) < ARTDMX_HEADER:
        raise PacketError("short", f"{len(b)} bytes, an ArtDmx header has 18")
    net = b[15]
    if net & 0x80:
        raise PacketError("bad_port_address", f"Net is 0x{net:02x}: the Port-Address has 15 bits")
    length = (b[16] << 8) | b[17]                       # offsets 16-17, high byte first
    if length % 2 or not 2 <= length <= 512:
        raise PacketError("bad_length", f"ArtDmx Length {length}: even, 2-512")
    if len(b) != ARTDMX_HEADER + length:
        cause = "short" if len(b) < ARTDMX_HEADER + length else "bad_length"
        raise PacketError(cause, f"ArtDmx Length {length}, the datagram carries "
                          f"{len(b) - ARTDMX_HEADER} data bytes")
    return ArtDmx(sequence=b[12], physical=b[13], port_address=(net << 8) | b[14],
                  data=b[ARTDMX_HEADER:])


def _name(text: str, size: int) -> bytes:
    """A NUL-terminated ASCII field of `size` bytes (ShortName 18, LongName 64, NodeReport 64)."""
    raw = text.encode("ascii", "replace")[:size - 1]
    return raw + bytes(size - len(raw))


def poll_reply(ip: str, short_name: str, long_name: str, port_addresses: list[int],
               mac: bytes = bytes(6), bind_index: int = 1) -> bytes:
    """One ArtPollReply (OpCode 0x2100) describing up to 4 output ports. The ports of one reply
    share NetSwitch and SubSwitch (Port-Address bits 14-4), so they must agree on those; use
    poll_replies for any list. `bind_index` is 1 for the root device, 2.. for the others."""
    if not 1 <= len(port_addresses) <= MAX_PORTS_PER_REPLY:
        raise ValueError("an ArtPollReply describes 1-4 ports")
    for pa in port_addresses:
        if not 0 <= pa <= 0x7FFF:
            raise ValueError(f"Port-Address {pa} is outside 0-32767")
    if len({pa >> 4 for pa in port_addresses}) != 1:
        raise ValueError("the ports of one ArtPollReply share Net and Sub-Net")
    if len(mac) != 6:
        raise ValueError("mac is 6 bytes")
    if not 0 <= bind_index <= 255:
        raise ValueError("bind_index is one byte")
    address = ipaddress.IPv4Address(ip).packed
    first = port_addresses[0]
    n = len(port_addresses)
    out = bytearray(POLL_REPLY_SIZE)
    out[0:8] = ID
    out[8:10] = OP_POLL_REPLY.to_bytes(2, "little")     # OpCode, low byte first
    out[10:14] = address                                # IP Address
    out[14:16] = PORT.to_bytes(2, "little")             # Port 0x1936, low byte first
    # 16-17 VersInfoH/L (firmware revision) 0
    out[18] = (first >> 8) & 0x7F                       # NetSwitch: Port-Address bits 14-8
    out[19] = (first >> 4) & 0x0F                       # SubSwitch: Port-Address bits 7-4
    out[20:22] = (0x00FF).to_bytes(2, "big")            # OemHi/Oem: 0x00ff, OemUnknown
    # 22 UbeaVersion 0, 23 Status1 0, 24-25 EstaMan 0
    out[26:44] = _name(short_name, 18)                  # PortName (short name)
    out[44:108] = _name(long_name, 64)                  # LongName
    out[108:172] = _name("#0001 [0000] OK", 64)         # NodeReport: RcPowerOk, count 0
    out[172:174] = n.to_bytes(2, "big")                 # NumPortsHi/Lo
    for i, pa in enumerate(port_addresses):
        out[174 + i] = 0x80                             # PortTypes: outputs from Art-Net, DMX512
        # 178 GoodInput, 182 GoodOutputA: 0 (no status reported)
        # 186 SwIn: 0 (no inputs)
        out[190 + i] = pa & 0x0F                        # SwOut: Port-Address bits 3-0
    # 194 AcnPriority, 195 SwMacro, 196 SwRemote, 197-199 Spare, 200 Style 0 (StNode)
    out[201:207] = mac                                  # MAC Hi..Lo
    out[207:211] = address                              # BindIp: the root device's IP
    out[211] = bind_index                               # BindIndex
    out[212] = 0x08                                     # Status2 bit 3: 15-bit Port-Address
    # 213-216 GoodOutputB, 217 Status3, 218-223 DefaultRespUID, 224-225 User,
    # 226-227 RefreshRate, 228.. Filler: 0
    return bytes(out)


def poll_replies(ip: str, short_name: str, long_name: str, port_addresses: list[int],
                 mac: bytes = bytes(6)) -> list[bytes]:
    """The ArtPollReply datagrams a node with these output Port-Addresses answers an ArtPoll
    with: the ports grouped by Net/Sub-Net, 4 to a reply, BindIndex 1, 2, ... (Art-Net 4
    "bind index": one node, several replies)."""
    unique = list(dict.fromkeys(port_addresses))
    if not unique:
        raise ValueError("a node has at least one port")
    groups: dict[int, list[int]] = {}
    for pa in unique:
        groups.setdefault(pa >> 4, []).append(pa)
    chunks = [ports[i:i + MAX_PORTS_PER_REPLY]
              for _, ports in sorted(groups.items()) for i in range(0, len(ports),
                                                                    MAX_PORTS_PER_REPLY)]
    if len(chunks) > 255:
        raise ValueError("more ports than 255 ArtPollReply bind indexes describe")
    return [poll_reply(ip, short_name, long_name, chunk, mac, bind_index=i + 1)
            for i, chunk in enumerate(chunks)]
