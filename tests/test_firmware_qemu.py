"""The STM32F4 firmware, built by `make firmware`, in QEMU's netduinoplus2 (STM32F405).

QEMU boots latpanel-full.bin (bootloader in sectors 0-1, the record, the application at 0x0800C000)
with `-kernel`, which loads a raw binary at address 0, the flash alias the chip boots from. The
bootloader checks the record and the image's CRC and starts the application, which answers
`latpanel info` over its USART1 (a pty) and accepts a frame; a flipped payload byte, an erased
slot or an ENTER_BOOTLOADER request keep the bootloader in charge instead. QEMU 7.2 has no flash
interface, so erase and program must come back as NAK FLASH_ERROR (not hang, not crash).

Also checks the size goals (application flash <= 48 KB, RAM <= 64 KB, bootloader <= 32 KB) for
hex256 and quad1024 and the layout of latpanel-full.bin. Every wait is bounded; QEMU is killed at
the end. The QEMU tests are skipped only when qemu-system-arm is not installed."""
import json
import os
import queue
import re
import shutil
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import serial

from latpanel.flash import HEADER_SIZE, read_image, write_image
from latpanel.protocol import StreamDecoder, decode_packet, encode_packet, wire
from latpanel.protocol.constants import MsgType, PixelFormat
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.messages import Ack, Info, Nak

ROOT = Path(__file__).resolve().parents[1]
QEMU = shutil.which("qemu-system-arm")
APP_SIZES = re.compile(r"application: flash (\d+) B of its 48 KB at 0x0800C000, RAM (\d+) B of 128 KB")
BOOT_SIZES = re.compile(r"bootloader: flash (\d+) B of its 32 KB at 0x08000000, RAM (\d+) B of 128 KB")
FLASH_GOAL, RAM_GOAL, BOOT_GOAL = 48 * 1024, 64 * 1024, 32 * 1024  # BOOT_GOAL: sectors 0-1
SECTOR = 16 * 1024  # sectors 0-1 (bootloader), 2 (record) and 3 (the slot's first) are 16 KB each
BOOT_END = 2 * SECTOR  # the bootloader's sectors 0-1 (stm32f4_memory.ld)
RECORD_END = BOOT_END + SECTOR  # the record sector 2; the slot follows

# The numbers come from the test vectors (the spec as code), not from either codec.
CONSTANTS = json.loads((ROOT / "protocol" / "vectors" / "constants.json").read_text())
T = CONSTANTS["types"]
E = CONSTANTS["errors"]
KEY = CONSTANTS["update"]["enter_bootloader_key"]
BOOTLOADER_PRESENT = CONSTANTS["update"]["info_flags"]["BOOTLOADER_PRESENT"]
IN_BOOTLOADER = CONSTANTS["update"]["info_flags"]["IN_BOOTLOADER"]


def boot_version() -> int:
    text = (ROOT / "firmware" / "src" / "boot" / "lp_boot.h").read_text()
    m = re.search(r"#define LP_BOOT_VERSION \(\((\d+)u << 16\) \| \((\d+)u << 8\) \| (\d+)u\)", text)
    assert m, "LP_BOOT_VERSION not found in lp_boot.h"
    major, minor, patch = (int(g) for g in m.groups())
    return (major << 16) | (minor << 8) | patch


def make_firmware(layout: str) -> tuple[Path, str]:
    """Builds BOARD=stm32f4 for hw_layouts/<layout>.json: (output directory, make's stdout)."""
    from firmware_build import make_firmware

    out, stdout = make_firmware("stm32f4", f"hw_layouts/{layout}.json")
    for name in ("latpanel.elf", "latpanel.bin", "latpanel.lpfw", "bootloader.elf", "bootloader.bin",
                 "latpanel-full.bin"):
        assert (out / name).is_file(), f"make firmware wrote no {name}"
    return out, stdout


def latpanel(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "latpanel", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def pad(data: bytes, size: int) -> bytes:
    assert len(data) <= size
    return data + b"\xff" * (size - len(data))


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
@pytest.mark.parametrize("layout", ["hex256", "quad1024"])
def test_firmware_size_goals(layout):
    _, stdout = make_firmware(layout)
    app, boot = APP_SIZES.search(stdout), BOOT_SIZES.search(stdout)
    assert app and boot, f"no size summary in:\n{stdout}"
    flash, ram = int(app.group(1)), int(app.group(2))
    assert flash <= FLASH_GOAL, f"{layout}: application flash {flash} B over the {FLASH_GOAL} B goal"
    assert ram <= RAM_GOAL, f"{layout}: RAM {ram} B over the {RAM_GOAL} B goal"
    assert int(boot.group(1)) <= BOOT_GOAL and int(boot.group(2)) <= RAM_GOAL, boot.group(0)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_full_image_is_bootloader_record_and_application():
    out, _ = make_firmware("hex256")
    boot = (out / "bootloader.bin").read_bytes()
    app = (out / "latpanel.bin").read_bytes()
    lpfw = (out / "latpanel.lpfw").read_bytes()
    full = (out / "latpanel-full.bin").read_bytes()
    assert 0 < len(boot) <= BOOT_END
    image = read_image(lpfw)
    assert image.load_address == 0x0800C000 and image.payload == app
    assert full == pad(boot, BOOT_END) + pad(lpfw[:HEADER_SIZE], SECTOR) + app
    # The chip boots from the bootloader's table (SP in RAM, reset vector in sectors 0-1, Thumb) and
    # the bootloader jumps through the application's (reset vector in the slot).
    sp, pc = struct.unpack_from("<II", full, 0)
    assert 0x20000000 < sp <= 0x20020000 and pc & 1 and 0x08000000 <= pc - 1 < 0x08008000
    sp, pc = struct.unpack_from("<II", full, RECORD_END)
    assert 0x20000000 < sp <= 0x20020000 and pc & 1 and 0x0800C000 <= pc - 1 < 0x0800C000 + len(app)
    # The signature the application looks for (magic "LPBL", version, ~magic) at 0x08000200.
    magic, version, check = struct.unpack_from("<III", full, 0x200)
    assert (magic, version, check) == (0x4C42504C, boot_version(), 0x4C42504C ^ 0xFFFFFFFF)


class Qemu:
    """qemu-system-arm with a flash image and USART1 on a pty; output collected by a thread."""

    def __init__(self, image: Path) -> None:
        self.proc = subprocess.Popen(
            [QEMU, "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-serial", "pty", "-kernel", str(image)],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)

    def pty(self, timeout: float = 20) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            m = re.search(r"char device redirected to (/dev/pts/\d+)", line)
            if m:
                return m.group(1)
        raise AssertionError(f"QEMU gave no pty within {timeout} s (exit {self.proc.poll()}):\n{''.join(self.output)}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def need_qemu():
    if QEMU is None:
        pytest.skip("qemu-system-arm is not installed (Debian package qemu-system-arm; `make setup` installs it)")


@pytest.fixture
def hex256():
    """The built hex256 firmware: (output directory, the full flash image's bytes)."""
    need_qemu()
    out, _ = make_firmware("hex256")
    return out, (out / "latpanel-full.bin").read_bytes()


@pytest.fixture
def boot_qemu(tmp_path):
    """boot_qemu(flash bytes) -> the pty of a QEMU running them; every QEMU is stopped at the end."""
    started = []

    def boot(flash: bytes, name: str = "flash.bin") -> str:
        path = tmp_path / name
        path.write_bytes(flash)
        q = Qemu(path)
        started.append(q)
        return q.pty()

    yield boot
    for q in started:
        q.stop()


class Link:
    """Raw packets to the panel over the pty: request payloads built with struct as SPEC.md
    section 8 lays them out, replies decoded by the codec and matched by the seq they name."""

    def __init__(self, port: str) -> None:
        self.port = serial.serial_for_url(port, timeout=0.05, write_timeout=10)
        self.decoder = StreamDecoder(2048)
        self.seq = 1000
        self.port.write(b"\x00")

    def close(self) -> None:
        self.port.close()

    def _replies(self, deadline: float):
        while time.monotonic() < deadline:
            for event in self.decoder.feed(self.port.read(4096)):
                if hasattr(event, "type") and event.type >= 0x80:
                    try:
                        yield decode_packet(event)
                    except Exception:  # a reply type this codec does not know yet: not ours
                        continue

    def hello(self, timeout: float = 15) -> Info:
        """HELLO until INFO, resent every 0.5 s: bytes that arrive while the panel resets are lost."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.seq += 1
            self.port.write(encode_packet(T["HELLO"], self.seq, struct.pack("<B", 1)))
            for msg in self._replies(min(deadline, time.monotonic() + 0.5)):
                if isinstance(msg, Info):
                    return msg
        raise AssertionError(f"no INFO within {timeout} s")

    def request(self, type_name: str, payload: bytes = b"", timeout: float = 10) -> Ack | Nak:
        """One update message; its ACK or NAK (the reply whose acked_seq is this packet's)."""
        self.seq += 1
        self.port.write(encode_packet(T[type_name], self.seq, payload))
        for msg in self._replies(time.monotonic() + timeout):
            if isinstance(msg, (Ack, Nak)) and msg.acked_seq == self.seq:
                assert msg.acked_type == T[type_name], msg
                return msg
        raise AssertionError(f"no reply to {type_name} within {timeout} s")

    def expect_nak(self, type_name: str, payload: bytes, error: str) -> None:
        reply = self.request(type_name, payload)
        assert isinstance(reply, Nak) and reply.error == E[error], f"{type_name}: {reply}, expected NAK {error}"

    def expect_ack(self, type_name: str, payload: bytes = b"") -> None:
        reply = self.request(type_name, payload)
        assert isinstance(reply, Ack), f"{type_name}: {reply}, expected ACK"


def flash_write(offset: int, data: bytes) -> bytes:
    return struct.pack("<II", offset, zlib.crc32(data)) + data


def info_json(port: str) -> dict:
    r = latpanel("info", "--port", port, "--json", "--timeout", "10", timeout=30)
    assert r.returncode == 0, f"latpanel info failed ({r.returncode}): {r.stderr}"
    return json.loads(r.stdout)


def send_requests(port: str, messages, what: str, first_seq: int = 100, timeout: float = 20) -> dict:
    """Writes messages (after a flush, numbered from first_seq) and waits until each of their types
    that the device ACKs (not FRAME_DATA) has its ACK; returns those ACKs by type. A NAK fails."""
    waiting = {msg.TYPE for msg in messages} - {MsgType.FRAME_DATA}
    acks = {}
    link = serial.serial_for_url(port, timeout=0.05, write_timeout=timeout)
    try:
        link.reset_input_buffer()
        link.write(b"\x00" + b"".join(wire(msg, first_seq + k) for k, msg in enumerate(messages)))
        decoder = StreamDecoder(1024)
        deadline = time.monotonic() + timeout
        while waiting and time.monotonic() < deadline:
            for event in decoder.feed(link.read(4096)):
                if not hasattr(event, "type") or event.type < 0x80:
                    continue
                msg = decode_packet(event)
                assert not isinstance(msg, Nak), f"the panel refused {what}: {msg}"
                if isinstance(msg, Ack) and msg.acked_type in waiting:
                    waiting.discard(msg.acked_type)
                    acks[msg.acked_type] = msg
    finally:
        link.close()
    assert not waiting, f"no ACK for {sorted(waiting)} within {timeout} s"
    return acks


def send_frame(port: str, info: dict, frame_id: int, cells: np.ndarray, timeout: float = 20):
    """Sends one frame (FRAME_DATA packets + PRESENT) and returns (its ACK, the PRESENT)."""
    packets = frame_packets(frame_id, cells, PixelFormat.RGB888, info["max_payload"])
    acks = send_requests(port, packets, "the frame", timeout=timeout)
    return acks[MsgType.PRESENT], packets[-1]


def test_qemu_bootloader_starts_the_application_which_answers_info_and_shows_a_frame(hex256, boot_qemu):
    expected = latpanel("layout", "check", str(ROOT / "hw_layouts" / "hex256.json"), "--json")
    assert expected.returncode == 0, expected.stderr
    layout = json.loads(expected.stdout)
    out, full = hex256

    port = boot_qemu(full)
    first = info_json(port)
    info, stats = first["info"], first["stats"]
    assert info["flags"] & BOOTLOADER_PRESENT and not info["flags"] & IN_BOOTLOADER, info
    assert info["firmware_version"] == read_image((out / "latpanel.lpfw").read_bytes()).firmware_version
    assert info["layout_id"] == layout["layout_id"]
    assert info["board_id"] == 2
    assert info["cells_per_module"] * info["module_count"] == layout["cells"]
    assert info["protocol_version"] == 1 and info["frame_buffers"] >= 1
    assert stats["frames_received"] == 0

    rng = np.random.default_rng(7)
    cells = rng.integers(0, 256, size=(layout["cells"], 3), dtype=np.uint8)
    ack, present = send_frame(port, info, 7, cells)
    assert ack.frame_id == 7
    assert info["frame_buffers"] - 1 <= ack.credits <= info["frame_buffers"]

    # The frame reaches the LEDs at the next refresh boundary of the scan (SysTick-timed in QEMU).
    deadline = time.monotonic() + 30
    while True:
        stats = info_json(port)["stats"]
        shown = (stats["frames_shown"] >= 1 and stats["shown_frame_id"] == 7
                 and stats["shown_frame_crc"] == present.frame_crc)
        if stats["frames_received"] >= 1 and shown:
            break
        assert time.monotonic() < deadline, f"frame not shown within 30 s: {stats}"
        time.sleep(0.5)
    assert stats["frames_received"] == 1 and stats["frame_crc_errors"] == 0
    assert stats["uptime_ms"] > first["stats"]["uptime_ms"]


def test_qemu_enter_bootloader_survives_the_reset_and_boot_or_reset_return(hex256, boot_qemu):
    out, full = hex256
    payload = (out / "latpanel.bin").read_bytes()
    built = read_image((out / "latpanel.lpfw").read_bytes())
    # A record with another version than the built-in one: the application's INFO must report
    # the record it was started from, read through the port's flash region at 0x08008000.
    record = write_image(payload, 2, built.layout_id, 0x020304, 0x0800C000)[:HEADER_SIZE]
    link = Link(boot_qemu(full[:BOOT_END] + pad(record, SECTOR) + full[RECORD_END:]))
    try:
        app = link.hello()
        assert app.flags == BOOTLOADER_PRESENT and app.firmware_version == 0x020304, app
        assert app.layout_id == built.layout_id and app.cells_per_module > 0

        link.expect_nak("ENTER_BOOTLOADER", struct.pack("<I", KEY ^ 1), "BAD_VALUE")
        assert link.hello().flags == BOOTLOADER_PRESENT  # a wrong key changes nothing
        link.expect_ack("ENTER_BOOTLOADER", struct.pack("<I", KEY))
        boot = link.hello()  # the request word in .noinit RAM survived QEMU's system reset
        assert boot.flags == BOOTLOADER_PRESENT | IN_BOOTLOADER, boot
        assert boot.firmware_version == boot_version() and boot.board_id == 2
        assert boot.layout_id == built.layout_id  # the installed image passes its CRC check
        assert (boot.cells_per_module, boot.module_count, boot.channels) == (0, 0, 0)
        link.expect_nak("SET_BRIGHTNESS", struct.pack("<B", 100), "WRONG_MODE")

        link.expect_ack("BOOT")
        again = link.hello()
        assert again.flags == BOOTLOADER_PRESENT and again.firmware_version == 0x020304, again

        link.expect_ack("ENTER_BOOTLOADER", struct.pack("<I", KEY))
        assert link.hello().flags & IN_BOOTLOADER
        link.expect_ack("RESET")  # the bootloader decides afresh: no request, a valid image
        assert link.hello().flags == BOOTLOADER_PRESENT
    finally:
        link.close()


def test_qemu_one_flipped_payload_byte_keeps_the_bootloader(hex256, boot_qemu):
    _, full = hex256
    flipped = bytearray(full)
    flipped[RECORD_END + 1000] ^= 0x01
    link = Link(boot_qemu(bytes(flipped)))
    try:
        info = link.hello()
        assert info.flags == BOOTLOADER_PRESENT | IN_BOOTLOADER, info
        assert info.layout_id == 0 and info.firmware_version == boot_version()
        link.expect_nak("BOOT", b"", "NO_IMAGE")  # never jumps into an image that fails its CRC
        # UPDATE_BEGIN erases the record sector first; QEMU cannot, and the read-back says so.
        link.expect_nak("UPDATE_BEGIN", full[BOOT_END:BOOT_END + HEADER_SIZE], "FLASH_ERROR")
        assert link.hello().flags == BOOTLOADER_PRESENT | IN_BOOTLOADER  # still serving
    finally:
        link.close()


def test_qemu_bootloader_alone_serves_and_reports_flash_errors(hex256, boot_qemu):
    out, full = hex256
    header = full[BOOT_END:BOOT_END + HEADER_SIZE]
    payload = (out / "latpanel.bin").read_bytes()
    assert len(payload) > 1024  # the first KB of it is what FLASH_WRITE tries below
    # A blank chip after the bootloader was written: the record sector and the slot's first
    # sector erased (0xFF).
    link = Link(boot_qemu(pad(full[:BOOT_END], BOOT_END) + b"\xff" * (2 * SECTOR)))
    try:
        info = link.hello()
        assert info.flags == BOOTLOADER_PRESENT | IN_BOOTLOADER and info.layout_id == 0, info
        assert info.frame_buffers == 1  # write window 1: programming stalls the receive interrupt
        link.expect_nak("BOOT", b"", "NO_IMAGE")
        link.expect_nak("FLASH_ERASE", struct.pack("<I", 0), "NO_UPDATE")
        link.expect_ack("UPDATE_BEGIN", header)  # the record sector already reads erased
        link.expect_ack("FLASH_ERASE", struct.pack("<I", 0))  # so does the slot's first sector
        # QEMU 7.2 has no flash interface: programming leaves the bytes as they were.
        link.expect_nak("FLASH_WRITE", flash_write(0, payload[:1024]), "FLASH_ERROR")
        link.expect_nak("UPDATE_VERIFY", b"", "VERIFY_FAILED")
        assert link.hello().flags == BOOTLOADER_PRESENT | IN_BOOTLOADER
    finally:
        link.close()


def test_qemu_erase_and_record_write_fail_as_flash_error(hex256, boot_qemu):
    out, full = hex256
    header = full[BOOT_END:BOOT_END + HEADER_SIZE]
    # A power cut after UPDATE_BEGIN: the record sector erased, the application still in the slot.
    link = Link(boot_qemu(full[:BOOT_END] + b"\xff" * SECTOR + full[RECORD_END:]))
    try:
        info = link.hello()
        assert info.flags == BOOTLOADER_PRESENT | IN_BOOTLOADER and info.layout_id == 0, info
        link.expect_ack("UPDATE_BEGIN", header)
        link.expect_nak("FLASH_ERASE", struct.pack("<I", 1), "BAD_OFFSET")
        link.expect_nak("FLASH_ERASE", struct.pack("<I", 0), "FLASH_ERROR")  # the bytes stay
        link.expect_nak("FLASH_WRITE", flash_write(4, bytes(16)), "FLASH_ERROR")
        # The slot still holds the image the header describes, so the CRC matches, but the
        # record cannot be written: FLASH_ERROR, and nothing becomes bootable.
        link.expect_nak("UPDATE_VERIFY", b"", "FLASH_ERROR")
        link.expect_nak("BOOT", b"", "NO_IMAGE")
        assert link.hello().flags == BOOTLOADER_PRESENT | IN_BOOTLOADER
    finally:
        link.close()


SMALL_RING = 64  # bytes: an hex256 frame (about 800 bytes on the wire) overfills it a dozen times
POLL_STALL = 1000000  # busy-loop passes after each poll: the main loop falls behind the link


def test_qemu_a_full_receive_ring_holds_the_byte_back_instead_of_losing_it(boot_qemu, tmp_path):
    """link.c under QEMU (the receive interrupt, no DMA): when its ring is full the byte must stay
    in USART1's DR, the interrupt masked until the main loop has read, and QEMU then keeps the
    host's next bytes in its pty. Built with a 64-byte ring (STM32_CFLAGS), every frame of four
    sent back to back overfills it many times over: all four must arrive whole, with no CRC,
    framing or frame-CRC error and no NAK. The same firmware with the byte dropped instead (what
    link.c did before: a build with that change, made by hand) lost bytes here: see README,
    "The emulated STM32F4 board"."""
    need_qemu()
    build = tmp_path / "build"
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "--no-print-directory", "firmware", "BOARD=stm32f4", "LAYOUT=hw_layouts/hex256.json",
                        f"BUILD={build}", f"STM32_CFLAGS=-DLP_STM32_RX_RING={SMALL_RING}u -DLP_STM32_TEST_POLL_STALL={POLL_STALL}u"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"make firmware failed:\n{r.stdout}\n{r.stderr}"
    port = boot_qemu((build / "firmware" / "stm32f4-hex256" / "latpanel-full.bin").read_bytes())
    first = info_json(port)
    info = first["info"]
    cells = np.random.default_rng(11).integers(0, 256, size=(info["cells_per_module"] * info["module_count"], 3),
                                              dtype=np.uint8)
    for k in range(4):
        ack, _ = send_frame(port, info, 20 + k, cells, timeout=60)
        assert ack.frame_id == 20 + k
    stats = info_json(port)["stats"]
    assert stats["frames_received"] == 4, stats
    assert (stats["crc_errors"], stats["frame_crc_errors"], stats["framing_errors"], stats["naks_sent"]) == \
        (0, 0, 0, 0), stats
