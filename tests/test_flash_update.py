"""The update engine (latpanel.flash.update) against FakeBoard, a Python model of SPEC section 8's
bootloader and application (a test double: the real bootloader is C and is exercised through the
simulator in test_cli_flash.py). The double lets these tests inject what a real link rarely does
on cue: bit errors in both directions, a NAK of one kind at one moment, a device that answers late,
a verify that fails, an application that does not start."""
from __future__ import annotations

import random
import struct
import zlib

import pytest

from latpanel.errors import RuntimeFailure, UserError
from latpanel.flash.image import read_image, write_image
from latpanel.flash.update import Updater, flash, sectors_to_write
from latpanel.protocol import PROTOCOL_VERSION, Packet, StreamDecoder, decode_packet, wire
from latpanel.protocol.constants import ENTER_BOOTLOADER_KEY, PROTOCOL_MINOR, ErrorCode, ImageState, MsgType
from latpanel.protocol.errors import ProtocolError
from latpanel.protocol.messages import Ack, Info, Nak, Sector, Slot

KB = 1024
RECORD = 16 * KB
SECTOR_SIZES = [16 * KB, 16 * KB, 64 * KB] + [128 * KB] * 7  # SPEC section 8: the STM32F4's, also the host's
SLOT_SIZE = sum(SECTOR_SIZES)
LAYOUT = 0x17B9A0C1
BOOT_VERSION = 0x000100
V010, V011 = 0x000100, 0x000101
LINE = {ErrorCode.BAD_CRC, ErrorCode.FRAMING, ErrorCode.OVERSIZE, ErrorCode.SHORT}


def sector_offsets():
    out, off = [], 0
    for size in SECTOR_SIZES:
        out.append((off, size))
        off += size
    return out


class FakeBoard:
    """A pyserial-like port whose other end is a board with a bootloader (SPEC section 8).

    Bytes the host writes wait in `inbox` and are handled when the host reads, so the host can
    have several packets in flight, as on a real link; `max_unanswered` records the most
    FLASH_WRITEs that were waiting at once. `ber` flips bits in both directions (seeded);
    `nak` maps a message type to an error to answer it with once; `log` lists every request handled."""

    def __init__(self, board_id=1, has_bootloader=True, window=4, max_payload=1024, ber=0.0, seed=0,
                 app_version_override=None, app_layout=LAYOUT):
        self.board_id = board_id
        self.has_bootloader = has_bootloader
        self.window = window
        self.max_payload = max_payload
        self.rng = random.Random(seed)
        self.ber = ber
        self.flash = bytearray(b"\xff" * (RECORD + SLOT_SIZE))
        self.mode = "boot" if has_bootloader else "app"
        self.app_version_override = app_version_override
        self.builtin_layout = app_layout
        self.decoder = StreamDecoder(max_payload)
        self.inbox = bytearray()
        self.outbox = bytearray()
        self.seq = 0
        self.update = None  # the UPDATE_BEGIN header's fields
        self.nak = {}
        self.log = []
        self.max_unanswered = 0
        self.timeout = 0.0
        self.corrupt_after_write = None  # slot offset whose byte flips after the write (VERIFY_FAILED)
        self.closed = False

    # ---- the image in flash
    def install(self, image_bytes):
        """As if a previous update had completed: payload in the slot, header in the record."""
        img = read_image(image_bytes)
        self.flash[RECORD:RECORD + img.payload_size] = img.payload
        self.flash[:36] = image_bytes[:36]
        self.mode = "app"

    def record(self):
        head = bytes(self.flash[:36])
        try:
            return head, struct.unpack_from("<4sHHHHIIIII", head)
        except struct.error:
            return head, None

    def image_state(self):
        head, f = self.record()
        if f is None or f[0] != b"LPFW" or zlib.crc32(head[:32]) != struct.unpack_from("<I", head, 32)[0]:
            return ImageState.NONE, None
        size, crc = f[7], f[8]
        ok = zlib.crc32(self.flash[RECORD:RECORD + size]) == crc
        return (ImageState.VALID if ok else ImageState.INVALID), f

    def slot_bytes(self):
        return bytes(self.flash[RECORD:])

    # ---- pyserial's side
    def write(self, data):
        self.inbox += self._noise(data)
        return len(data)

    @property
    def in_waiting(self):
        self._run()
        return len(self.outbox)

    def read(self, n=1):
        self._run()
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def close(self):
        self.closed = True

    def _noise(self, data):
        if not self.ber:
            return bytes(data)
        out = bytearray(data)
        for k in range(len(out)):
            for bit in range(8):
                if self.rng.random() < self.ber:
                    out[k] ^= 1 << bit
        return bytes(out)

    def _send(self, msg):
        self.outbox += self._noise(wire(msg, self.seq & 0xFFFF))
        self.seq += 1

    def _ack(self, p, credits=None):
        self._send(Ack(p.seq, p.type, self.window if credits is None else credits, 0xFFFF))

    def _nak(self, p, code):
        self._send(Nak(p.seq, p.type, code, self.window, 0xFFFF))

    def _run(self):
        if not self.inbox:
            return
        data, self.inbox = bytes(self.inbox), bytearray()
        events = self.decoder.feed(data)
        writes = sum(1 for e in events if isinstance(e, Packet) and e.type == MsgType.FLASH_WRITE)
        self.max_unanswered = max(self.max_unanswered, writes)
        for ev in events:
            if not isinstance(ev, Packet):
                self._send(Nak(0, 0, ev.code, self.window, 0xFFFF))
                continue
            self._handle(ev)

    # ---- the device
    def _info(self, seq=0):
        """The INFO answering the HELLO numbered seq (1.1: it names it and counts the free buffers:
        the bootloader's W, the application's 3, which no frame here ever takes)."""
        state, f = self.image_state()
        if self.mode == "boot":
            return Info(PROTOCOL_VERSION, 3, self.board_id, BOOT_VERSION,
                        f[5] if state == ImageState.VALID else 0, 0, 0, self.max_payload, self.window, 0, 0, 0,
                        PROTOCOL_MINOR, seq, self.window)
        version = f[6] if f is not None else 0x000001
        if self.app_version_override is not None:
            version = self.app_version_override
        return Info(PROTOCOL_VERSION, 1 if self.has_bootloader else 0, self.board_id, version,
                    f[5] if f is not None else self.builtin_layout, 256, 4, 1024, 3, 3, 12, 3,
                    PROTOCOL_MINOR, seq, 3)

    def _handle(self, p):
        try:
            msg = decode_packet(p)
        except ProtocolError as exc:
            self._nak(p, exc.code)
            return
        self.log.append((self.mode, MsgType(p.type).name))
        if p.type in self.nak:
            self._nak(p, self.nak.pop(p.type))
            return
        t = p.type
        if t == MsgType.HELLO:
            self._send(self._info(p.seq))
            return
        if self.mode == "app":
            if t == MsgType.ENTER_BOOTLOADER:
                if msg.key != ENTER_BOOTLOADER_KEY:
                    self._nak(p, ErrorCode.BAD_VALUE)
                elif not self.has_bootloader:
                    self._nak(p, ErrorCode.WRONG_MODE)
                else:
                    self._ack(p)
                    self.mode = "boot"
                    self.update = None
                    self.outbox += b"\x00"  # the bootloader's flush at start
            elif t in (MsgType.BOOT, MsgType.RESET):
                self._ack(p)
            else:
                self._nak(p, ErrorCode.WRONG_MODE)
            return
        if t == MsgType.ENTER_BOOTLOADER:
            self._ack(p)
        elif t == MsgType.GET_SLOT:
            state, f = self.image_state()
            entries = [Sector(o, s, zlib.crc32(self.flash[RECORD + o:RECORD + o + s])) for o, s in sector_offsets()]
            part = entries[msg.first:msg.first + 4]  # a short page, so the host has to ask again
            self._send(Slot(p.seq, SLOT_SIZE, state, f[6] if f else 0, f[5] if f else 0, len(entries), msg.first,
                            tuple(part)))
        elif t == MsgType.UPDATE_BEGIN:
            f = struct.unpack_from("<4sHHHHIIIII", msg.data)
            if f[0] != b"LPFW" or zlib.crc32(msg.data[:32]) != struct.unpack_from("<I", msg.data, 32)[0]:
                self._nak(p, ErrorCode.BAD_VALUE)
            elif f[3] != self.board_id:
                self._nak(p, ErrorCode.WRONG_BOARD)
            elif not 0 < f[7] <= SLOT_SIZE:
                self._nak(p, ErrorCode.TOO_LARGE)
            else:
                self.flash[:RECORD] = b"\xff" * RECORD
                self.update = (msg.data, f)
                self._ack(p)
        elif t == MsgType.FLASH_ERASE:
            starts = dict(sector_offsets())
            if self.update is None:
                self._nak(p, ErrorCode.NO_UPDATE)
            elif msg.offset not in starts:
                self._nak(p, ErrorCode.BAD_OFFSET)
            else:
                o = RECORD + msg.offset
                self.flash[o:o + starts[msg.offset]] = b"\xff" * starts[msg.offset]
                self._ack(p)
        elif t == MsgType.FLASH_WRITE:
            if zlib.crc32(msg.data) != msg.data_crc:
                self._nak(p, ErrorCode.CHUNK_CRC)
            elif self.update is None:
                self._nak(p, ErrorCode.NO_UPDATE)
            elif not msg.data or msg.offset + len(msg.data) > self.update[1][7]:
                self._nak(p, ErrorCode.BAD_OFFSET)
            else:
                o = RECORD + msg.offset
                old = self.flash[o:o + len(msg.data)]
                new = bytes(a & b for a, b in zip(old, msg.data))  # NOR: a write only clears bits
                self.flash[o:o + len(msg.data)] = new
                if self.corrupt_after_write is not None and msg.offset <= self.corrupt_after_write < \
                        msg.offset + len(msg.data):
                    self.flash[RECORD + self.corrupt_after_write] ^= 0x01
                if new != msg.data:
                    self._nak(p, ErrorCode.FLASH_ERROR)
                else:
                    self._ack(p)
        elif t == MsgType.UPDATE_VERIFY:
            if self.update is None:
                self._nak(p, ErrorCode.NO_UPDATE)
                return
            data, f = self.update
            if zlib.crc32(self.flash[RECORD:RECORD + f[7]]) != f[8]:
                self._nak(p, ErrorCode.VERIFY_FAILED)
            else:
                self.flash[:36] = data
                self._ack(p)
        elif t == MsgType.BOOT:
            if self.image_state()[0] != ImageState.VALID:
                self._nak(p, ErrorCode.NO_IMAGE)
            else:
                self._ack(p)
                self.mode = "app"
        elif t == MsgType.RESET:
            self._ack(p)
            self.update = None
            self.mode = "app" if self.image_state()[0] == ImageState.VALID else "boot"
        else:
            self._nak(p, ErrorCode.WRONG_MODE)


def make_image(version=V011, board=1, layout=LAYOUT, size=300 * KB, seed=1, load=0):
    payload = random.Random(seed).randbytes(size)
    return write_image(payload, board, layout, version, load)


def run(board, image_bytes, **kw):
    warnings = []
    kw.setdefault("warn", warnings.append)
    kw.setdefault("hello_timeout", 2.0)
    kw.setdefault("reply_timeout", 0.2)
    summary = flash(board, read_image(image_bytes), name="test.lpfw", port_name="fake", **kw)
    return summary, warnings


def covered_sectors(size):
    return sum(1 for o, _ in sector_offsets() if o < size)


# ---- the plan

def test_sectors_to_write_compares_with_the_image_padded_with_ff():
    img = read_image(make_image(size=40 * KB))
    blank = [Sector(o, s, zlib.crc32(b"\xff" * s)) for o, s in sector_offsets()]
    differ, same = sectors_to_write(img, blank)
    assert [s.offset for s in differ] == [0, 16 * KB, 32 * KB] and same == []  # the third holds 8 KB of it
    slot = img.payload + b"\xff" * (SLOT_SIZE - img.payload_size)
    held = [Sector(o, s, zlib.crc32(slot[o:o + s])) for o, s in sector_offsets()]
    assert sectors_to_write(img, held) == ([], held[:3])
    slot = slot[:20 * KB] + b"\x00" + slot[20 * KB + 1:]
    held = [Sector(o, s, zlib.crc32(slot[o:o + s])) for o, s in sector_offsets()]
    assert [s.offset for s in sectors_to_write(img, held)[0]] == [16 * KB]


# ---- whole updates

def test_first_install_into_a_blank_board_writes_the_image_and_boots_it():
    board = FakeBoard()
    image = make_image()
    s, warnings = run(board, image)
    img = read_image(image)
    assert board.slot_bytes()[:img.payload_size] == img.payload
    assert board.flash[:36] == image[:36] and board.mode == "app"
    n = covered_sectors(img.payload_size)
    assert (s["sectors_written"], s["sectors_skipped"], s["sectors_total"]) == (n, 0, n)
    assert s["bytes_written"] == img.payload_size and s["old_version"] is None and s["new_version"] == "0.1.1"
    assert any("cannot be checked" in w for w in warnings)  # a blank bootloader reports layout 0
    assert board._info().firmware_version == V011


def test_the_same_image_again_writes_nothing_but_still_verifies_and_boots():
    board = FakeBoard()
    image = make_image()
    board.install(image)
    board.log.clear()
    s, _ = run(board, image)
    assert s["sectors_written"] == 0 and s["sectors_skipped"] == covered_sectors(300 * KB) and s["bytes_written"] == 0
    kinds = [k for _, k in board.log]
    assert "FLASH_WRITE" not in kinds and "FLASH_ERASE" not in kinds
    assert kinds.count("UPDATE_VERIFY") == 1 and kinds.count("BOOT") == 1
    assert ("app", "ENTER_BOOTLOADER") in board.log and s["old_version"] == "0.1.1"


def test_one_changed_byte_writes_exactly_one_sector():
    board = FakeBoard()
    old = make_image(version=V010)
    board.install(old)
    payload = bytearray(read_image(old).payload)
    payload[100 * KB] ^= 0x5A  # in the 128 KB sector at 96 KB
    new = write_image(bytes(payload), 1, LAYOUT, V011, 0)
    board.log.clear()
    s, _ = run(board, new)
    assert s["sectors_written"] == 1 and s["bytes_written"] == 128 * KB
    assert [k for _, k in board.log].count("FLASH_ERASE") == 1
    assert (s["old_version"], s["new_version"]) == ("0.1.0", "0.1.1")
    assert board.slot_bytes()[:len(payload)] == payload


def test_writes_are_pipelined_up_to_the_window_and_never_beyond():
    for window in (1, 3, 6):
        board = FakeBoard(window=window)
        s, _ = run(board, make_image(size=64 * KB))
        assert board.max_unanswered == window, window
        assert s["window"] == window and s["chunk_bytes"] == 1024 - 8


def test_chunks_follow_max_payload():
    board = FakeBoard(max_payload=200)
    s, _ = run(board, make_image(size=5000))
    assert s["chunk_bytes"] == 192 and board.slot_bytes()[:5000] == read_image(make_image(size=5000)).payload


def test_line_noise_both_ways_is_cured_by_resending():
    board = FakeBoard(ber=2e-6, seed=7)
    image = make_image(size=200 * KB)
    s, _ = run(board, image, attempts=20)
    assert board.slot_bytes()[:200 * KB] == read_image(image).payload and board.mode == "app"
    assert s["resends"] > 0 and s["line_errors"] > 0


def test_a_chunk_crc_nak_resends_the_chunk():
    board = FakeBoard()
    board.nak[MsgType.FLASH_WRITE] = ErrorCode.CHUNK_CRC
    s, _ = run(board, make_image(size=20 * KB))
    assert s["resends"] >= 1 and board.mode == "app"


# ---- refusals

def test_an_image_for_another_board_is_refused_before_anything_is_sent_but_hello():
    board = FakeBoard(board_id=1)
    board.install(make_image(version=V010))
    before = bytes(board.flash)
    with pytest.raises(UserError, match=r"board STM32F405/407 \(2\).*host port \(simulator\) \(1\)"):
        run(board, make_image(board=2, load=0x0800C000))
    assert {k for _, k in board.log} == {"HELLO"} and bytes(board.flash) == before and board.mode == "app"


def test_an_image_for_another_layout_is_refused_unless_forced():
    board = FakeBoard()
    board.install(make_image(version=V010))
    with pytest.raises(UserError, match="layout 0badcafe.*--force"):
        run(board, make_image(layout=0x0BADCAFE))
    assert board.mode == "app" and {k for _, k in board.log} == {"HELLO"}
    s, warnings = run(board, make_image(layout=0x0BADCAFE), force=True)
    assert s["forced"] and any("--force" in w for w in warnings) and s["layout_id"] == "0badcafe"


def test_a_board_without_bootloader_is_a_runtime_failure_naming_dfu():
    board = FakeBoard(has_bootloader=False)
    with pytest.raises(RuntimeFailure, match="--dfu"):
        run(board, make_image(layout=LAYOUT))


def test_an_image_linked_for_another_address_is_refused_before_the_device_is_touched():
    board = FakeBoard(board_id=2)
    with pytest.raises(UserError, match="0x08008000"):
        run(board, make_image(board=2, load=0x08008000))
    assert {k for _, k in board.log} == {"HELLO"}


def test_an_image_larger_than_the_slot_is_refused_and_the_old_image_runs_again():
    board = FakeBoard()
    old = make_image(version=V010)
    board.install(old)
    with pytest.raises(UserError, match="slot"):
        run(board, make_image(size=SLOT_SIZE + 1))
    assert board.mode == "app" and board.flash[:36] == old[:36]
    assert ("boot", "RESET") in board.log and ("boot", "UPDATE_BEGIN") not in board.log


@pytest.mark.parametrize("code, error, words", [
    (ErrorCode.WRONG_BOARD, UserError, "another board"),
    (ErrorCode.TOO_LARGE, UserError, "does not fit"),
    (ErrorCode.FLASH_ERROR, RuntimeFailure, "FLASH_ERROR"),
    (ErrorCode.BAD_VALUE, RuntimeFailure, "UPDATE_BEGIN refused with BAD_VALUE"),
])
def test_device_refusals_of_update_begin_name_the_error(code, error, words):
    board = FakeBoard()
    board.nak[MsgType.UPDATE_BEGIN] = code
    with pytest.raises(error, match=words):
        run(board, make_image())
    assert ("boot", "FLASH_ERASE") not in board.log


def test_a_failed_verify_is_a_runtime_failure_and_the_device_stays_in_its_bootloader():
    board = FakeBoard()
    board.corrupt_after_write = 5000
    with pytest.raises(RuntimeFailure, match="verification failed"):
        run(board, make_image(size=20 * KB))
    assert board.mode == "boot" and board.image_state()[0] == ImageState.NONE


def test_an_application_that_reports_another_version_did_not_start():
    board = FakeBoard(app_version_override=V010)
    with pytest.raises(RuntimeFailure, match="did not start"):
        run(board, make_image(size=20 * KB))


def test_no_boot_leaves_a_verified_image_in_the_bootloader():
    board = FakeBoard()
    s, _ = run(board, make_image(size=20 * KB), boot=False)
    assert board.mode == "boot" and board.image_state()[0] == ImageState.VALID and not s["booted"]
    assert ("boot", "BOOT") not in board.log


def test_silence_is_a_runtime_failure():
    class Silent:
        timeout = 0

        def write(self, data):
            return len(data)

        def read(self, n=1):
            return b""

    with pytest.raises(RuntimeFailure, match="no answer from fake within 0.3 s"):
        Updater(Silent(), read_image(make_image(size=100)), name="x", port_name="fake", hello_timeout=0.3).run()


def test_progress_counts_the_bytes_to_write():
    board = FakeBoard()
    seen = []
    run(board, make_image(size=50 * KB), progress=lambda done, total: seen.append((done, total)))
    assert seen[0] == (0, 50 * KB) and seen[-1] == (50 * KB, 50 * KB)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
