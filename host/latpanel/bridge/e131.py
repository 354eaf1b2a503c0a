"""E1.31 (sACN) datagrams, after ANSI E1.31-2016 "Lightweight streaming protocol for transport of
DMX512 using ACN": a pure decoder (no sockets), the receiver's sequence rule and the multicast
address of a universe.

`parse(datagram)` returns a DataPacket (Table 4-1) or a SyncPacket (Table 4-2), or raises
PacketError. Causes: "short" (truncated: fewer octets than the packet type or a Flags & Length
field says), "bad_preamble" (5.1/5.2), "bad_identifier" (5.3), "bad_length" (a Flags & Length
flag nibble that is not 0x7, a length or count that disagrees with the datagram otherwise, a
datagram longer than its packet type allows), "bad_vector",
"bad_dmp" (7.3-7.5 constants), "bad_universe", "bad_sync_address", "bad_priority", and
"discovery" for a Universe Discovery Packet (Table 4-3): well-formed, just not for a receiver of
data, so counted apart from the errors.

Offsets below are the octet offsets of Table 4-1/4-2 (all multi-octet fields big-endian, 5.
"network byte order").
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from .errors import PacketError

# --- Root Layer (section 5, Table 4-1 octets 0-37) ---
PREAMBLE_SIZE = 0x0010                     # 5.1, octets 0-1
POSTAMBLE_SIZE = 0x0000                    # 5.2, octets 2-3
ACN_PACKET_IDENTIFIER = b"ASC-E1.17\x00\x00\x00"  # 5.3, octets 4-15
VECTOR_ROOT_E131_DATA = 0x00000004         # 5.5 / Appendix A, octets 18-21
VECTOR_ROOT_E131_EXTENDED = 0x00000008
# --- Framing Layer (section 6) ---
VECTOR_E131_DATA_PACKET = 0x00000002       # 6.2.1, Table 4-1 octets 40-43
VECTOR_E131_EXTENDED_SYNCHRONIZATION = 0x00000001  # 6.3.1, Table 4-2 octets 40-43
VECTOR_E131_EXTENDED_DISCOVERY = 0x00000002        # 6.4.1, Table 4-3 octets 40-43
# --- DMP Layer (section 7) ---
VECTOR_DMP_SET_PROPERTY = 0x02             # 7.2, octet 117
ADDRESS_TYPE_DATA_TYPE = 0xA1              # 7.3, octet 118
FIRST_PROPERTY_ADDRESS = 0x0000            # 7.4, octets 119-120
ADDRESS_INCREMENT = 0x0001                 # 7.5, octets 121-122

FLAGS = 0x7                                # 5.4: the top 4 bits of every Flags & Length field
ROOT_LENGTH_OFFSET = 16                    # root PDU length counts from octet 16 (5.4)
FRAMING_OFFSET = 38                        # framing PDU length counts from octet 38 (6.1)
DMP_OFFSET = 115                           # DMP PDU length counts from octet 115 (7.1)
DATA_HEADER = 126                          # octet 125 is the START Code, slots from 126
DATA_PACKET_MIN = DATA_HEADER              # START Code only: property value count 1 (7.6)
DATA_PACKET_MAX = DATA_HEADER + 512        # 638 octets: 512 slots
SYNC_PACKET_SIZE = 49                      # Table 4-2: octets 0-48
MAX_SLOTS = 512

UNIVERSE_MIN, UNIVERSE_MAX = 1, 63999      # 6.2.7 (Universe); 0 and 64000-65535 are reserved
PRIORITY_MAX = 200                         # 6.2.3 (Priority): 0-200, default 100

OPTION_PREVIEW_DATA = 0x80                 # 6.2.6 (Options) bit 7
OPTION_STREAM_TERMINATED = 0x40            # bit 6
OPTION_FORCE_SYNCHRONIZATION = 0x20        # bit 5

SEQUENCE_WINDOW = 20                       # 6.7.2: drop if -20 < (new - last) <= 0


@dataclass(frozen=True)
class DataPacket:
    """An E1.31 Data Packet (Table 4-1)."""

    cid: bytes                     # octets 22-37, the source's component identifier (5.6)
    source_name: str               # octets 44-107, UTF-8 up to the first NUL (6.2.2); lenient:
    #                                a name filling all 64 octets is kept, bad UTF-8 becomes U+FFFD
    priority: int                  # octet 108, 0-200 (6.2.3)
    sync_address: int              # octets 109-110, 0 = not synchronized (6.2.4.1)
    sequence: int                  # octet 111 (6.2.5, 6.7.2)
    preview_data: bool             # octet 112 bit 7 (6.2.6)
    stream_terminated: bool        # octet 112 bit 6
    force_synchronization: bool    # octet 112 bit 5
    universe: int                  # octets 113-114, 1-63999 (6.2.7)
    start_code: int                # octet 125 (DMX512-A START Code; 0x00 = dimmer data)
    data: bytes                    # octets 126.., the slots after the START Code, 0-512 of them


@dataclass(frozen=True)
class SyncPacket:
    """An E1.31 Synchronization Packet (Table 4-2)."""

    cid: bytes                     # octets 22-37
    sequence: int                  # octet 44 (6.3.2)
    sync_address: int              # octets 45-46, 1-63999 (6.3.3)


def _u16(b: bytes, i: int) -> int:
    return (b[i] << 8) | b[i + 1]


def _u32(b: bytes, i: int) -> int:
    return int.from_bytes(b[i:i + 4], "big")


def _check_flags_length(b: bytes, offset: int, layer: str) -> None:
    """5.4 / 6.1 / 7.1: flags 0x7 in the top 4 bits, the PDU length (from `offset` to the end of
    the datagram) in the low 12."""
    field = _u16(b, offset)
    if field >> 12 != FLAGS:
        raise PacketError("bad_length", f"{layer} flags are 0x{field >> 12:x}, not 0x7")
    if field & 0x0FFF != len(b) - offset:
        # More than arrived: a truncated datagram; less: trailing octets no layer accounts for.
        raise PacketError("short" if field & 0x0FFF > len(b) - offset else "bad_length", f"{layer} length is {field & 0x0FFF}, the datagram "
                          f"has {len(b) - offset} octets from octet {offset}")


def _universe(value: int, what: str, cause: str) -> int:
    if not UNIVERSE_MIN <= value <= UNIVERSE_MAX:
        raise PacketError(cause, f"{what} {value} is outside 1-63999")
    return value


def parse(datagram: bytes) -> DataPacket | SyncPacket:
    """Decode one E1.31 datagram, or raise PacketError naming why it is dropped."""
    b = bytes(datagram)
    if len(b) < FRAMING_OFFSET + 6:           # root layer and the framing layer's F&L + vector
        raise PacketError("short", f"{len(b)} octets, an E1.31 packet has at least 44")
    # Root Layer, Table 4-1 octets 0-37.
    if _u16(b, 0) != PREAMBLE_SIZE or _u16(b, 2) != POSTAMBLE_SIZE:
        raise PacketError("bad_preamble", f"preamble/post-amble sizes are 0x{_u16(b, 0):04x}/"
                          f"0x{_u16(b, 2):04x}, not 0x0010/0x0000")
    if b[4:16] != ACN_PACKET_IDENTIFIER:
        raise PacketError("bad_identifier", f"ACN packet identifier is {b[4:16]!r}")
    _check_flags_length(b, ROOT_LENGTH_OFFSET, "root layer")
    root_vector = _u32(b, 18)
    cid = b[22:38]
    framing_vector = _u32(b, 40)
    if root_vector == VECTOR_ROOT_E131_DATA:
        return _data_packet(b, cid, framing_vector)
    if root_vector == VECTOR_ROOT_E131_EXTENDED:
        if framing_vector == VECTOR_E131_EXTENDED_SYNCHRONIZATION:
            return _sync_packet(b, cid)
        if framing_vector == VECTOR_E131_EXTENDED_DISCOVERY:
            raise PacketError("discovery", "an E1.31 Universe Discovery Packet (Table 4-3)")
        raise PacketError("bad_vector", f"extended framing vector is 0x{framing_vector:08x}")
    raise PacketError("bad_vector", f"root layer vector is 0x{root_vector:08x}")


def _data_packet(b: bytes, cid: bytes, framing_vector: int) -> DataPacket:
    if framing_vector != VECTOR_E131_DATA_PACKET:
        raise PacketError("bad_vector", f"data framing vector is 0x{framing_vector:08x}")
    if len(b) < DATA_PACKET_MIN:
        raise PacketError("short", f"{len(b)} octets, a data packet has at least 126")
    if len(b) > DATA_PACKET_MAX:
        raise PacketError("bad_length", f"{len(b)} octets, a data packet has at most 638")
    _check_flags_length(b, FRAMING_OFFSET, "framing layer")
    _check_flags_length(b, DMP_OFFSET, "DMP layer")
    # DMP Layer constants, 7.2-7.5 (octets 117-122).
    if b[117] != VECTOR_DMP_SET_PROPERTY:
        raise PacketError("bad_vector", f"DMP vector is 0x{b[117]:02x}, not 0x02")
    if b[118] != ADDRESS_TYPE_DATA_TYPE:
        raise PacketError("bad_dmp", f"DMP address & data type is 0x{b[118]:02x}, not 0xa1")
    if _u16(b, 119) != FIRST_PROPERTY_ADDRESS:
        raise PacketError("bad_dmp", f"DMP first property address is {_u16(b, 119)}, not 0")
    if _u16(b, 121) != ADDRESS_INCREMENT:
        raise PacketError("bad_dmp", f"DMP address increment is {_u16(b, 121)}, not 1")
    count = _u16(b, 123)                     # 7.6: START Code + slots, 1-513
    if count != len(b) - (DATA_HEADER - 1):
        raise PacketError("bad_length", f"DMP property value count is {count}, the datagram "
                          f"carries {len(b) - (DATA_HEADER - 1)} values")
    # Framing Layer fields, octets 44-114.
    priority = b[108]
    if priority > PRIORITY_MAX:
        raise PacketError("bad_priority", f"priority {priority} is above 200")
    sync_address = _u16(b, 109)
    if sync_address != 0:
        _universe(sync_address, "synchronization address", "bad_sync_address")
    universe = _universe(_u16(b, 113), "universe", "bad_universe")
    options = b[112]
    name = b[44:108].split(b"\x00", 1)[0]
    return DataPacket(
        cid=cid, source_name=name.decode("utf-8", "replace"), priority=priority,
        sync_address=sync_address, sequence=b[111],
        preview_data=bool(options & OPTION_PREVIEW_DATA),
        stream_terminated=bool(options & OPTION_STREAM_TERMINATED),
        force_synchronization=bool(options & OPTION_FORCE_SYNCHRONIZATION),
        universe=universe, start_code=b[125], data=b[DATA_HEADER:])


def _sync_packet(b: bytes, cid: bytes) -> SyncPacket:
    if len(b) < SYNC_PACKET_SIZE:
        raise PacketError("short", f"{len(b)} octets, a synchronization packet has 49")
    _check_flags_length(b, FRAMING_OFFSET, "framing layer")
    if len(b) != SYNC_PACKET_SIZE:
        raise PacketError("bad_length", f"{len(b)} octets, a synchronization packet has 49")
    # Table 4-2: octet 44 sequence, 45-46 synchronization address, 47-48 reserved (ignored, 6.3.4).
    sync_address = _universe(_u16(b, 45), "synchronization address", "bad_sync_address")
    return SyncPacket(cid=cid, sequence=b[44], sync_address=sync_address)


def multicast_group(universe: int) -> str:
    """9.3.1 / Table 9-1: universe U is sent to 239.255.(U >> 8).(U & 0xff)."""
    if not isinstance(universe, int) or not UNIVERSE_MIN <= universe <= UNIVERSE_MAX:
        raise ValueError(f"universe {universe!r} is outside 1-63999")
    return f"239.255.{universe >> 8}.{universe & 0xFF}"


def sequence_is_old(last: int, new: int) -> bool:
    """6.7.2: a packet is out of order (dropped) when (new - last), as a signed 8-bit number, is
    in (-20, 0]: a repeat or one of the 19 before the last. Anything else (including a large
    backwards jump, a restarted source) is accepted."""
    diff = (new - last) & 0xFF
    if diff >= 0x80:
        diff -= 0x100
    return -SEQUENCE_WINDOW < diff <= 0


class SequenceFilter:
    """The 6.7.2 out-of-order rule per (source CID, universe), remembering at most `max_keys`
    streams: past that the least recently seen one is forgotten (its next packet is accepted as
    a first one)."""

    def __init__(self, max_keys: int = 1024) -> None:
        if max_keys < 1:
            raise ValueError("max_keys must be at least 1")
        self.max_keys = max_keys
        self._last: OrderedDict[tuple[bytes, int], int] = OrderedDict()

    def accept(self, cid: bytes, universe: int, sequence: int) -> bool:
        """True when the packet is to be processed (and its sequence becomes the last one)."""
        key = (bytes(cid), universe)
        last = self._last.get(key)
        if last is not None:
            self._last.move_to_end(key)
            if sequence_is_old(last, sequence):
                return False
        self._last[key] = sequence & 0xFF
        if len(self._last) > self.max_keys:
            self._last.popitem(last=False)
        return True

    def forget(self, cid: bytes, universe: int) -> None:
        """Drop one stream's state (e.g. after a stream_terminated packet, 6.2.6)."""
        self._last.pop((bytes(cid), universe), None)

    def __len__(self) -> int:
        return len(self._last)
