"""The firmware update over a panel's link (protocol/SPEC.md section 8), what `latpanel flash` runs.

    summary = flash(port, image, name="latpanel.lpfw", port_name="/dev/ttyUSB0", force=False)

`port` is an open pyserial-like object (write(bytes), read(n), a settable `timeout`, optionally
`in_waiting`): a real UART, a pty of `latpanel sim`, or a `sim://` URL's in-process panel; nothing
here knows which. The sequence: HELLO -> INFO and the board / layout checks (nothing written before
they pass), ENTER_BOOTLOADER and HELLO until the bootloader answers, GET_SLOT pages -> the sectors
whose CRC differs from the image padded with 0xFF, UPDATE_BEGIN, per differing sector FLASH_ERASE
and its FLASH_WRITE chunks with up to W = INFO.frame_buffers unanswered, UPDATE_VERIFY, BOOT, HELLO
until the application answers with the image's version.

Resending is always safe (SPEC: erasing an erased sector, writing the same bytes again, verifying
twice), so every lost request or reply is answered by sending again, a bounded number of times.
Refusals that are the image's fault are UserError (exit 2), everything the device or link does
wrong is RuntimeFailure (exit 1); each is one line naming the port.
"""
from __future__ import annotations

import sys
import time
import zlib
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import RuntimeFailure, UserError
from ..protocol import PROTOCOL_VERSION, StreamDecoder, wire
from ..protocol.constants import FLASH_WRITE_OVERHEAD, ErrorCode, ImageState, InfoFlag, MsgType
from ..protocol.handshake import NoInfo, VersionRefused, await_info, device_messages
from ..protocol.messages import (Ack, Boot, EnterBootloader, FlashErase, FlashWrite, GetSlot, Hello, Info, Nak,
                                 Reset, Sector, Slot, UpdateBegin, UpdateVerify)
from ..protocol.constants import BOARD_NAMES, board_text
from .image import BOARD_HOST, BOARD_STM32F4, FirmwareImage, version_text
from . import stm32f4_map

# Where each board's application slot starts (SPEC section 8 table): an image linked for another
# address is refused before the device is touched, not by the bootloader after the old image is gone.
SLOT_ADDRESS = {BOARD_HOST: 0, BOARD_STM32F4: stm32f4_map.SLOT_ADDRESS}

HELLO_RETRY_S = 0.5  # the longest wait between two HELLOs (protocol.hello_backoff)
READ_POLL_S = 0.002
# Packets the device could not read (NAK acked_type 0): a line problem, answered by resending.
LINE_ERRORS = {ErrorCode.BAD_CRC, ErrorCode.FRAMING, ErrorCode.OVERSIZE, ErrorCode.SHORT}
# NAKs of a FLASH_WRITE that mean its bytes were damaged on the way, not that the update is wrong.
RESEND_ERRORS = LINE_ERRORS | {ErrorCode.CHUNK_CRC, ErrorCode.NOT_READY}
# NAKs that are the image's fault (exit 2); any other NAK is the device's or the link's (exit 1).
IMAGE_ERRORS = {ErrorCode.WRONG_BOARD, ErrorCode.TOO_LARGE}


def error_name(code: int) -> str:
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"error {code}"


class Refused(Exception):
    """The device answered a request with a NAK that resending does not cure."""

    def __init__(self, request: str, nak: Nak) -> None:
        super().__init__(f"{request} refused with {error_name(nak.error)}")
        self.request = request
        self.code = nak.error


@dataclass
class SlotMap:
    slot_size: int
    image_state: int
    image_version: int
    image_layout_id: int
    sectors: list[Sector] = field(default_factory=list)


class Link:
    """The port as a byte stream with read(timeout); failures become RuntimeFailure. `port` is a
    stream.transport.Transport (what `latpanel flash` opens: any port form) or a pyserial-like
    object (write, read(n), a settable timeout, optionally in_waiting), which is wrapped as one.

    `reopen` (a function that opens the port again) is for devices that leave the bus when they
    reset: a USB panel goes away at ENTER_BOOTLOADER and at BOOT and comes back as a new device
    (a new tty, a new USB/IP import). When the port goes away, it is opened again for up to
    `reopen_timeout` seconds; what was being written is lost with the reset, and the requests'
    resends (Client) carry on. Without it, or when it does not come back, that is a RuntimeFailure."""

    def __init__(self, port, name: str, reopen: Callable[[], object] | None = None,
                 reopen_timeout: float = 10.0) -> None:
        from ..stream.transport import SerialTransport, Transport, TransportGone

        self._gone = TransportGone
        try:
            self.transport = port if isinstance(port, Transport) else SerialTransport.wrap(port, name)
        except TransportGone as exc:  # the port went away after it was opened
            raise RuntimeFailure(f"{name}: cannot configure the port: {exc}") from None
        self.name = name
        self.reopen, self.reopen_timeout = reopen, reopen_timeout
        self.bytes_written = 0
        self.reopens = 0

    def _reopened(self) -> bool:
        """The port opened again after it went away (True), or not within reopen_timeout."""
        if self.reopen is None:
            return False
        try:
            self.transport.close()
        except Exception:  # it is gone already
            pass
        deadline = time.monotonic() + self.reopen_timeout
        while True:
            try:
                self.transport = self.reopen()
                self.reopens += 1
                return True
            except (RuntimeFailure, self._gone, OSError):  # not back yet
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.05)

    def write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
        except self._gone as exc:
            if not self._reopened():
                raise RuntimeFailure(f"{self.name}: cannot write: {exc}") from None
        self.bytes_written += len(data)

    def read(self, timeout: float) -> bytes:
        try:
            return self.transport.read(timeout)
        except self._gone as exc:  # the device went away while we waited
            if not self._reopened():
                raise RuntimeFailure(f"{self.name}: cannot read: {exc}") from None
            return b""

    def close(self) -> None:
        try:
            self.transport.close()
        except Exception:
            pass


class Client:
    """Requests and their replies on one link: sequence numbers, resends, NAK matching.

    Sequence numbers are kept unwrapped inside and sent mod 65536; a reply's acked_seq is unwrapped
    against the newest number sent (replies are never 32768 packets late)."""

    def __init__(self, link: Link, clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.clock = clock
        self.decoder = StreamDecoder(1024)  # SPEC: hosts accept device packets up to 1024 payload bytes
        self._seq = 0
        self.resends = 0
        self.line_errors = 0  # NAKs for packets the device could not read, and damaged replies

    def send(self, msg) -> int:
        seq = self._seq
        self._seq += 1
        self.link.write(wire(msg, seq & 0xFFFF))
        return seq

    def unwrap(self, s16: int) -> int:
        last = self._seq - 1
        return last - ((last - s16) & 0xFFFF)

    def replies(self, timeout: float) -> list:
        """The device messages that arrive within timeout (at least one read)."""
        return device_messages(self.decoder.feed(self.link.read(timeout)), self.link.name, RuntimeFailure,
                               self._noise)

    def _noise(self) -> None:
        self.line_errors += 1

    def hello(self, want: Callable[[Info], bool], timeout: float, on_other: Callable[[Info], None] | None = None,
              what: str = "INFO") -> Info:
        """HELLO until an INFO that `want` accepts (protocol.handshake, HELLOs up to HELLO_RETRY_S
        apart); other INFOs go to on_other."""
        try:
            return await_info(lambda: self.send(Hello(PROTOCOL_VERSION)), self.replies, self.clock, timeout,
                              self.link.name, want, on_other, what, retry_s=HELLO_RETRY_S)
        except (NoInfo, VersionRefused) as exc:
            raise RuntimeFailure(str(exc)) from None

    def request(self, msg, name: str, timeout: float, attempts: int, reply: type = Ack):
        """Send msg until its reply (an Ack or Slot naming one of its seqs) comes; Refused for a NAK
        that names it (other than a line error), RuntimeFailure after `attempts` sends."""
        seqs: set[int] = set()
        for attempt in range(attempts):
            if attempt:
                self.resends += 1
            seqs.add(self.send(msg))
            deadline = self.clock() + timeout
            lost = False
            while not lost and self.clock() < deadline:
                for r in self.replies(min(0.02, max(0.0, deadline - self.clock()))):
                    if isinstance(r, reply) and self.unwrap(r.acked_seq) in seqs and \
                            (reply is not Ack or r.acked_type == msg.TYPE):
                        return r
                    if isinstance(r, Nak):
                        if r.acked_type == 0 and r.error in LINE_ERRORS:
                            self.line_errors += 1
                            lost = True  # our request may be the packet that was damaged: send again now
                        elif self.unwrap(r.acked_seq) in seqs and r.acked_type == msg.TYPE:
                            if r.error in RESEND_ERRORS:
                                lost = True
                            else:
                                raise Refused(name, r)
        raise RuntimeFailure(f"no answer from {self.link.name} to {name} after {attempts} tries")

    def write_chunks(self, chunks: list[tuple[int, bytes]], window: int, timeout: float, attempts: int,
                     on_done: Callable[[int], None]) -> None:
        """FLASH_WRITE every (offset, data) chunk with up to `window` unanswered.

        The device answers packets in order, so a reply to a later chunk means that earlier ones
        still unanswered were lost (or their reply was): they are sent again at once rather than
        after a timeout. A CHUNK_CRC / NOT_READY NAK resends that chunk; any other NAK is Refused."""
        queue = deque(range(len(chunks)))
        in_flight: OrderedDict[int, int] = OrderedDict()  # seq -> chunk index, in sending order
        tries = [0] * len(chunks)
        last_reply = self.clock()

        def resend(indices: list[int]) -> None:
            self.resends += len(indices)
            queue.extendleft(reversed(indices))

        while queue or in_flight:
            while queue and len(in_flight) < window:
                k = queue.popleft()
                tries[k] += 1
                if tries[k] > attempts:
                    off = chunks[k][0]
                    raise RuntimeFailure(f"writing offset 0x{off:x} on {self.link.name} failed {attempts} times "
                                         f"(line errors: {self.line_errors}); the device stays in its bootloader")
                off, data = chunks[k]
                in_flight[self.send(FlashWrite(off, zlib.crc32(data), data))] = k
            for r in self.replies(0.005):
                if isinstance(r, Nak) and r.acked_type == 0:
                    self.line_errors += 1  # which packet it was shows when a later one is answered
                    continue
                if not isinstance(r, (Ack, Nak)) or r.acked_type != MsgType.FLASH_WRITE:
                    continue
                seq = self.unwrap(r.acked_seq)
                if seq not in in_flight:
                    continue  # the answer to a chunk already resent
                last_reply = self.clock()
                older = [s for s in in_flight if s < seq]
                resend([in_flight.pop(s) for s in older])
                k = in_flight.pop(seq)
                if isinstance(r, Ack):
                    on_done(len(chunks[k][1]))
                elif r.error in RESEND_ERRORS:
                    resend([k])
                else:
                    raise Refused(f"FLASH_WRITE at offset 0x{chunks[k][0]:x}", r)
            if in_flight and self.clock() - last_reply > timeout:
                resend(list(in_flight.values()))  # nothing came back: the window's tail was lost
                in_flight.clear()
                last_reply = self.clock()


def sectors_to_write(image: FirmwareImage, sectors: list[Sector]) -> tuple[list[Sector], list[Sector]]:
    """(differing, identical): the slot sectors the payload covers, split by whether what the
    device holds (its CRC) equals the image's bytes there padded with 0xFF to the sector's size."""
    differ, same = [], []
    payload = image.payload
    for s in sectors:
        if s.offset >= image.payload_size:
            continue
        want = payload[s.offset:s.offset + s.size].ljust(s.size, b"\xff")
        (same if zlib.crc32(want) == s.crc else differ).append(s)
    return differ, same


def _check_sectors(sectors: list[Sector], slot_size: int, name: str) -> None:
    offset = 0
    for s in sectors:
        if s.offset != offset or s.size == 0:
            raise RuntimeFailure(f"the bootloader on {name} lists a slot sector at 0x{s.offset:x} (+{s.size}), "
                                 f"expected one at 0x{offset:x}")
        offset += s.size
    if offset != slot_size:
        raise RuntimeFailure(f"the bootloader on {name} lists sectors of {offset} bytes for a {slot_size}-byte slot")


class Updater:
    """One update of one device; `state` says where the device is if it stops half-way:
    "application" (nothing changed), "bootloader" (entered, old image intact), "updating" (the
    record is erased: the device stays in its bootloader until an update completes), "done"."""

    def __init__(self, port, image: FirmwareImage, *, name: str, port_name: str, force: bool = False,
                 boot: bool = True, progress: Callable[[int, int], None] | None = None,
                 warn: Callable[[str], None] | None = None, hello_timeout: float = 5.0,
                 reply_timeout: float = 0.5, erase_timeout: float = 10.0, attempts: int = 8,
                 clock: Callable[[], float] = time.monotonic, reopen: Callable[[], object] | None = None) -> None:
        self.image = image
        self.name = name
        self.port_name = port_name
        self.force = force
        self.boot = boot
        self.progress = progress or (lambda done, total: None)
        self.warn = warn or (lambda line: print(f"latpanel: warning: {line}", file=sys.stderr))
        self.hello_timeout = hello_timeout
        self.reply_timeout = reply_timeout
        self.erase_timeout = erase_timeout
        self.attempts = attempts
        self.clock = clock
        self.link = Link(port, port_name, reopen, reopen_timeout=max(hello_timeout, 5.0))
        self.client = Client(self.link, clock)
        self.state = "application"
        self.forced = False

    # ---- the whole sequence
    def run(self) -> dict:
        t0 = self.clock()
        img = self.image
        self.link.write(b"\x00")  # flush (SPEC section 1): ends whatever a previous user left half-sent
        info = self.client.hello(lambda i: True, self.hello_timeout)
        self._check_device(info)
        old_version = None if info.flags & InfoFlag.IN_BOOTLOADER else info.firmware_version
        if not info.flags & InfoFlag.IN_BOOTLOADER:
            info = self._enter_bootloader()
        self.state = "bootloader"
        slot = self._slot()
        if old_version is None and slot.image_state == ImageState.VALID:
            old_version = slot.image_version
        if img.payload_size > slot.slot_size:
            self._leave_bootloader()
            raise UserError(f"{self.name}: the payload is {img.payload_size} bytes, the application slot on "
                            f"{self.port_name} holds {slot.slot_size}")
        differ, same = sectors_to_write(img, slot.sectors)
        total = sum(min(s.size, img.payload_size - s.offset) for s in differ)
        t_write = self.clock()
        wire_before = self.link.bytes_written
        self._request(UpdateBegin(img.header), "UPDATE_BEGIN", self.reply_timeout * 4)
        self.state = "updating"
        chunk = info.max_payload - FLASH_WRITE_OVERHEAD
        window = max(1, info.frame_buffers)
        if chunk < 1:
            raise RuntimeFailure(f"the bootloader on {self.port_name} announces max_payload {info.max_payload}: "
                                 f"no room for FLASH_WRITE data")
        done = 0
        self.progress(0, total)

        def advance(n: int) -> None:
            nonlocal done
            done += n
            self.progress(done, total)

        for s in differ:
            self._request(FlashErase(s.offset), f"FLASH_ERASE at 0x{s.offset:x}", self.erase_timeout,
                          attempts=3)
            end = min(s.offset + s.size, img.payload_size)
            chunks = [(o, img.payload[o:min(o + chunk, end)]) for o in range(s.offset, end, chunk)]
            try:
                self.client.write_chunks(chunks, window, self.reply_timeout, self.attempts, advance)
            except Refused as exc:
                raise self._refusal(exc) from None
        self._request(UpdateVerify(), "UPDATE_VERIFY", self.erase_timeout, attempts=3)
        write_s = self.clock() - t_write
        wire_bytes = self.link.bytes_written - wire_before
        self.state = "bootloader"  # a complete, verified image: BOOT or a reset starts it
        if not self.boot:  # no application to ask: the version comes back from the record (GET_SLOT)
            after = self._slot()
            if after.image_state != ImageState.VALID or after.image_version != img.firmware_version:
                raise RuntimeFailure(f"the bootloader on {self.port_name} holds no valid image of version "
                                     f"{version_text(img.firmware_version)} after UPDATE_VERIFY")
            new_version = after.image_version
        else:
            self._request(Boot(), "BOOT", self.reply_timeout * 4)
            new_info = self.client.hello(lambda i: not i.flags & InfoFlag.IN_BOOTLOADER, self.hello_timeout,
                                         what="INFO from the new application")
            if new_info.firmware_version != img.firmware_version:
                raise RuntimeFailure(f"the device on {self.port_name} runs firmware "
                                     f"{version_text(new_info.firmware_version)} after the update, not the image's "
                                     f"{version_text(img.firmware_version)}: the new image did not start")
            new_version = new_info.firmware_version
        self.state = "done"
        return {
            "image": self.name,
            "port": self.port_name,
            "board_id": img.board_id,
            "board": BOARD_NAMES.get(img.board_id, "unknown"),
            "layout_id": f"{img.layout_id:08x}",
            "device_layout_id": f"{info.layout_id:08x}",
            "forced": self.forced,
            "old_version": None if old_version is None else version_text(old_version),
            "new_version": version_text(new_version),  # read back: INFO, or the record with --no-boot
            "booted": self.boot,
            "sectors_written": len(differ),
            "sectors_skipped": len(same),
            "sectors_total": len(differ) + len(same),
            "bytes_written": total,
            "payload_size": img.payload_size,
            "payload_crc": f"{img.payload_crc:08x}",
            "seconds": self.clock() - t0,
            "write_seconds": write_s,
            "wire_bytes": wire_bytes,
            "window": window,
            "chunk_bytes": chunk,
            "resends": self.client.resends,
            "line_errors": self.client.line_errors,
        }

    # ---- steps
    def _check_device(self, info: Info) -> None:
        img = self.image
        if info.board_id != img.board_id:
            raise UserError(f"{self.name} is for board {board_text(img.board_id)}, the device on {self.port_name} "
                            f"is {board_text(info.board_id)}")
        if img.load_address != SLOT_ADDRESS.get(img.board_id, img.load_address):
            raise UserError(f"{self.name} is linked for 0x{img.load_address:08x}, the application slot of "
                            f"{board_text(img.board_id)} starts at 0x{SLOT_ADDRESS[img.board_id]:08x}")
        in_boot = bool(info.flags & InfoFlag.IN_BOOTLOADER)
        if not info.flags & InfoFlag.BOOTLOADER_PRESENT and not in_boot:
            raise RuntimeFailure(f"the device on {self.port_name} has no bootloader (INFO flags bit 0 clear): "
                                 f"a first install needs --dfu")
        if in_boot and info.layout_id == 0:
            self.warn(f"the device on {self.port_name} is in its bootloader with no valid application: "
                      f"its layout cannot be checked")
        elif info.layout_id != img.layout_id:
            if not self.force:
                raise UserError(f"{self.name} is built for layout {img.layout_id:08x}, the panel on "
                                f"{self.port_name} has layout {info.layout_id:08x}; --force flashes anyway")
            self.forced = True
            self.warn(f"flashing layout {img.layout_id:08x} onto a panel with layout {info.layout_id:08x} (--force)")

    def _enter_bootloader(self) -> Info:
        """ENTER_BOOTLOADER, then HELLO until the bootloader answers; an application that answers
        instead missed the request (or its ACK went out before the reset): ask again."""
        asked = [0.0]

        def ask() -> None:
            self.client.send(EnterBootloader())
            asked[0] = self.clock()

        def again(app: Info) -> None:
            if self.clock() - asked[0] >= 1.0:
                ask()

        ask()
        deadline = self.clock() + 0.3
        while self.clock() < deadline:  # the application refuses at once if it has no bootloader
            for r in self.client.replies(0.02):
                if isinstance(r, Nak) and r.acked_type == MsgType.ENTER_BOOTLOADER:
                    if r.error == ErrorCode.WRONG_MODE:
                        raise RuntimeFailure(f"the device on {self.port_name} has no bootloader: "
                                             f"a first install needs --dfu")
                    raise RuntimeFailure(f"the device on {self.port_name} refused ENTER_BOOTLOADER with "
                                         f"{error_name(r.error)}")
                if isinstance(r, Ack) and r.acked_type == MsgType.ENTER_BOOTLOADER:
                    deadline = 0.0
                    break
        return self.client.hello(lambda i: bool(i.flags & InfoFlag.IN_BOOTLOADER), self.hello_timeout,
                                 on_other=again, what="INFO from the bootloader")

    def _slot(self) -> SlotMap:
        first = 0
        slot = None
        while True:
            r = self._request(GetSlot(first), "GET_SLOT", self.reply_timeout * 4, reply=Slot)
            if slot is None:
                slot = SlotMap(r.slot_size, r.image_state, r.image_version, r.image_layout_id)
            slot.sectors += r.sectors
            if r.first != first:
                raise RuntimeFailure(f"the bootloader on {self.port_name} answered GET_SLOT {first} from {r.first}")
            first += len(r.sectors)
            if first >= r.sector_count or not r.sectors:
                break
        if len(slot.sectors) != r.sector_count:
            raise RuntimeFailure(f"the bootloader on {self.port_name} announces {r.sector_count} sectors and "
                                 f"lists {len(slot.sectors)}")
        _check_sectors(slot.sectors, slot.slot_size, self.port_name)
        return slot

    def _leave_bootloader(self) -> None:
        """Before UPDATE_BEGIN the old image is intact: RESET lets the device run it again."""
        try:
            self._request(Reset(), "RESET", self.reply_timeout * 2, attempts=3)
        except (RuntimeFailure, UserError):
            pass  # it stays in the bootloader: safe, and the refusal matters more
        self.state = "application"

    def _request(self, msg, name: str, timeout: float, attempts: int | None = None, reply: type = Ack):
        try:
            return self.client.request(msg, name, timeout, attempts or self.attempts, reply)
        except Refused as exc:
            raise self._refusal(exc) from None

    def _refusal(self, exc: Refused) -> Exception:
        code = exc.code
        where = f"the bootloader on {self.port_name}"
        if code == ErrorCode.WRONG_BOARD:
            return UserError(f"{where} refused {self.name}: it is for another board ({exc})")
        if code == ErrorCode.TOO_LARGE:
            return UserError(f"{where} refused {self.name}: the image does not fit its slot ({exc})")
        if code == ErrorCode.VERIFY_FAILED:
            return RuntimeFailure(f"{where}: verification failed, the CRC of what was written is not the image's "
                                  f"(the device stays in its bootloader; run latpanel flash again)")
        if code == ErrorCode.NO_IMAGE:
            return RuntimeFailure(f"{where} has no bootable image after the update ({exc})")
        if code == ErrorCode.FLASH_ERROR:
            return RuntimeFailure(f"{where}: the flash failed ({exc}); the device stays in its bootloader")
        return RuntimeFailure(f"{where}: {exc}")


def flash(port, image: FirmwareImage, **kwargs) -> dict:
    """The whole update of the device on an open port; see Updater for the keyword arguments."""
    return Updater(port, image, **kwargs).run()
