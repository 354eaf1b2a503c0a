"""The simulator with a flash file: the host port's boot ROM and the real bootloader logic
on the file, driven through sim:// with packets built per protocol/SPEC.md section 8 (raw struct
payloads, so these tests check the byte layout of the spec, not the Python codec's classes)."""
import select
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import serial

import latpanel.sim.serial_url  # noqa: F401  (registers sim://)
from latpanel.errors import UserError
from latpanel.flash.image import read_image, write_image
from latpanel.protocol import Packet, StreamDecoder, decode_packet, encode_packet, wire
from latpanel.protocol.constants import ENTER_BOOTLOADER_KEY, ErrorCode, MsgType, PixelFormat
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.messages import Hello
from latpanel.sim.engine import FLASH_FILE_SIZE, SimPanel

ROOT = Path(__file__).resolve().parent.parent
QUAD = ROOT / "hw_layouts" / "quad1024.json"
RECORD_SECTOR = 16 * 1024  # the slot starts here in the file (SPEC section 8, host port row)
SLOT_SECTOR_KB = [16, 16, 64, 128, 128, 128, 128, 128, 128, 128]
BOOT_VERSION = (0 << 16) | (1 << 8) | 0  # LP_BOOT_VERSION in firmware/src/boot/lp_boot.h
TOL = 10  # perceived_uint8 is the colour sent within LUT rounding


@pytest.fixture(scope="module")
def image():
    """The built quad1024 host image (latpanel.lpfw), checked."""
    from firmware_build import make_firmware

    out, _ = make_firmware("host", QUAD)
    return (out / "latpanel.lpfw").read_bytes()


class Device:
    """A host on a sim:// port (or on an open serial port): one request at a time, replies matched
    by acked_seq."""

    def __init__(self, flash: Path | None, port=None) -> None:
        if port is None:
            url = f"sim://{QUAD}?speed=0" + ("" if flash is None else f"&flash={flash}")
            port = serial.serial_for_url(url, timeout=0.02)
        self.port = port
        self.decoder = StreamDecoder(2048)
        self.seq = 0
        self.backlog: list = []
        self.port.write(b"\x00")

    @property
    def panel(self):
        return self.port.runner.panel

    def in_bootloader(self) -> bool:
        with self.port.runner.panel_lock:
            return self.panel.in_bootloader

    def dark(self) -> bool:
        with self.port.runner.panel_lock:
            return not self.panel.perceived().any()

    def close(self) -> None:
        self.port.close()

    def send(self, type_: int, payload: bytes = b"") -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(encode_packet(type_, self.seq, payload))
        return self.seq

    def wait(self, match, timeout: float = 30.0) -> Packet:
        """The first packet received that matches; the ones before it that do not are dropped,
        those decoded after it are kept for the next wait."""
        deadline = time.monotonic() + timeout
        while True:
            while self.backlog:
                ev = self.backlog.pop(0)
                if isinstance(ev, Packet) and match(ev):
                    return ev
            if time.monotonic() >= deadline:
                raise AssertionError("no reply from the simulated panel")
            self.backlog = list(self.decoder.feed(self.port.read(65536)))

    def reply(self, seq: int, timeout: float = 30.0) -> Packet:
        """The ACK, NAK or SLOT answering seq (all start with acked_seq u16)."""
        return self.wait(lambda p: p.type in (MsgType.ACK, MsgType.NAK, MsgType.SLOT)
                         and struct.unpack_from("<H", p.payload)[0] == seq, timeout)

    def request(self, type_: int, payload: bytes = b"") -> Packet:
        return self.reply(self.send(type_, payload))

    def ack(self, type_: int, payload: bytes = b"") -> None:
        p = self.request(type_, payload)
        assert p.type == MsgType.ACK, f"{MsgType(type_).name}: {decode_packet(p)}"

    def nak(self, type_: int, payload: bytes = b"") -> int:
        p = self.request(type_, payload)
        assert p.type == MsgType.NAK, f"{MsgType(type_).name} was not refused: {decode_packet(p)}"
        return decode_packet(p).error

    def hello(self):
        self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(wire(Hello(1), self.seq))
        return decode_packet(self.wait(lambda p: p.type == MsgType.INFO))

    def slot(self, first: int = 0) -> dict:
        p = self.request(MsgType.GET_SLOT, struct.pack("<H", first))
        assert p.type == MsgType.SLOT, decode_packet(p)
        _, size, state, version, layout_id, count, first_ = struct.unpack_from("<HIBIIHH", p.payload)
        sectors = [struct.unpack_from("<III", p.payload, 19 + 12 * k) for k in range((len(p.payload) - 19) // 12)]
        return {"slot_size": size, "image_state": state, "image_version": version, "image_layout_id": layout_id,
                "sector_count": count, "first": first_, "sectors": sectors}

    def show_frame(self, frame_id: int, cells: np.ndarray, max_payload: int) -> None:
        """Sends a frame and waits until the panel shows it."""
        data = b""
        for msg in frame_packets(frame_id, cells, PixelFormat.RGB888, max_payload):
            self.seq = (self.seq + 1) & 0xFFFF
            data += wire(msg, self.seq)
        self.port.write(data)
        p = self.reply(self.seq)
        assert p.type == MsgType.ACK, decode_packet(p)
        deadline = time.monotonic() + 30
        while True:
            with self.port.runner.panel_lock:
                stats = self.panel.stats()
                seen = self.panel.perceived_uint8()
            if stats["shown_frame_id"] == frame_id and stats["frames_shown"] >= 1 and \
                    np.abs(seen.astype(int) - cells).max() <= TOL:
                return
            assert time.monotonic() < deadline, f"frame {frame_id} not shown: {stats}"
            time.sleep(0.05)


def update(dev: Device, lpfw: bytes) -> None:
    """The update sequence of SPEC section 8 by hand, in the bootloader: every sector the payload
    covers erased and written, W FLASH_WRITEs in flight."""
    info = dev.hello()
    assert info.flags == 3
    img = read_image(lpfw)
    dev.ack(MsgType.UPDATE_BEGIN, lpfw[:36])
    chunk = info.max_payload - 8
    window = info.frame_buffers
    assert chunk > 0 and window >= 1
    covered = 0
    for offset, size, _crc in dev.slot()["sectors"]:
        if offset >= img.payload_size:
            break
        dev.ack(MsgType.FLASH_ERASE, struct.pack("<I", offset))
        covered = offset + size
    assert covered >= img.payload_size
    in_flight = []
    for at in range(0, img.payload_size, chunk):
        data = img.payload[at:at + chunk]
        in_flight.append(dev.send(MsgType.FLASH_WRITE, struct.pack("<II", at, zlib.crc32(data)) + data))
        if len(in_flight) == window:
            p = dev.reply(in_flight.pop(0))
            assert p.type == MsgType.ACK, decode_packet(p)
    for seq in in_flight:
        p = dev.reply(seq)
        assert p.type == MsgType.ACK, decode_packet(p)
    dev.ack(MsgType.UPDATE_VERIFY)


def boot_application(dev: Device):
    dev.ack(MsgType.BOOT)
    deadline = time.monotonic() + 30
    while True:  # SPEC: HELLO until an INFO with bit 1 clear
        info = dev.hello()
        if not info.flags & 2:
            return info
        assert time.monotonic() < deadline, "the application did not start"


@pytest.fixture
def updated(tmp_path, image):
    """A flash file holding the built image, installed through the bootloader."""
    flash = tmp_path / "flash.bin"
    dev = Device(flash)
    try:
        update(dev, image)
    finally:
        dev.close()
    return flash


def test_a_new_flash_file_comes_up_in_the_bootloader(tmp_path):
    flash = tmp_path / "new.bin"
    dev = Device(flash)
    try:
        info = dev.hello()
        assert info.flags == 3 and info.board_id == 1 and info.layout_id == 0
        assert info.firmware_version == BOOT_VERSION
        assert info.cells_per_module == info.module_count == info.channels == 0
        assert dev.in_bootloader()
        slot = dev.slot()
        assert slot["image_state"] == 0 and slot["sector_count"] == len(SLOT_SECTOR_KB)
        assert [s[1] for s in slot["sectors"]] == [kb * 1024 for kb in SLOT_SECTOR_KB]
        assert slot["slot_size"] == sum(SLOT_SECTOR_KB) * 1024 == FLASH_FILE_SIZE - RECORD_SECTOR
        # the bootloader shows nothing and refuses display messages
        assert dev.nak(MsgType.SET_BRIGHTNESS, bytes([128])) == ErrorCode.WRONG_MODE
        assert dev.dark()
        # RESET: the ACK arrives although the device resets, and with no image it stays
        dev.ack(MsgType.RESET)
        assert dev.hello().flags == 3
        assert dev.nak(MsgType.BOOT) == ErrorCode.NO_IMAGE
    finally:
        dev.close()
    assert flash.read_bytes() == b"\xff" * FLASH_FILE_SIZE  # created erased, and whole


def test_a_full_update_boots_the_image_and_frames_show_again(tmp_path, image):
    img = read_image(image)
    flash = tmp_path / "flash.bin"
    dev = Device(flash)
    try:
        update(dev, image)
        slot = dev.slot()
        assert slot["image_state"] == 1 and slot["image_version"] == img.firmware_version
        assert slot["image_layout_id"] == img.layout_id
        info = boot_application(dev)
        assert info.flags == 1  # a bootloader is present, this is the application
        assert info.firmware_version == img.firmware_version and info.layout_id == img.layout_id
        assert not dev.in_bootloader()
        cells = np.random.default_rng(7).integers(0, 256, (1024, 3), dtype=np.uint8)
        dev.show_frame(5, cells, info.max_payload)
    finally:
        dev.close()
    data = flash.read_bytes()
    assert len(data) == FLASH_FILE_SIZE
    assert data[:36] == image[:36]  # the record is the image's header
    assert data[RECORD_SECTOR:RECORD_SECTOR + img.payload_size] == img.payload


def test_the_version_comes_from_the_record(tmp_path, image):
    """The same payload packed with another version: INFO reports the record's, not the build's."""
    img = read_image(image)
    other = write_image(img.payload, img.board_id, img.layout_id, 0x00020304, img.load_address)
    assert other[16:20] != image[16:20]
    dev = Device(tmp_path / "flash.bin")
    try:
        update(dev, other)
        assert boot_application(dev).firmware_version == 0x00020304
    finally:
        dev.close()


def test_restarting_on_the_same_file_boots_the_application_directly(updated, image):
    img = read_image(image)
    dev = Device(updated)
    try:
        assert not dev.in_bootloader()
        info = dev.hello()
        assert info.flags == 1 and info.firmware_version == img.firmware_version
        cells = np.full((1024, 3), 200, np.uint8)
        dev.show_frame(1, cells, info.max_payload)
    finally:
        dev.close()


def test_enter_bootloader_from_the_application_leaves_the_file_unchanged(updated, image):
    img = read_image(image)
    before = updated.read_bytes()
    dev = Device(updated)
    try:
        info = dev.hello()
        assert info.flags == 1
        dev.show_frame(2, np.full((1024, 3), 255, np.uint8), info.max_payload)
        assert dev.nak(MsgType.ENTER_BOOTLOADER, struct.pack("<I", 0x12345678)) == ErrorCode.BAD_VALUE
        dev.ack(MsgType.ENTER_BOOTLOADER, struct.pack("<I", ENTER_BOOTLOADER_KEY))  # the ACK survives the reset
        boot = dev.hello()
        assert boot.flags == 3 and boot.layout_id == img.layout_id  # its image passes the CRC check
        assert dev.in_bootloader()
        assert dev.dark(), "the panel must go dark in the bootloader"
        with dev.port.runner.panel_lock:
            stats = dev.panel.stats()
        assert stats["frames_shown"] == 0  # the bootloader keeps no display
        # and back: BOOT starts the application, which shows frames again
        info = boot_application(dev)
        assert info.flags == 1
        dev.show_frame(3, np.full((1024, 3), 90, np.uint8), info.max_payload)
    finally:
        dev.close()
    assert updated.read_bytes() == before


def test_a_corrupted_payload_byte_comes_up_in_the_bootloader(updated):
    data = bytearray(updated.read_bytes())
    data[RECORD_SECTOR + 1000] ^= 0x01
    updated.write_bytes(bytes(data))
    dev = Device(updated)
    try:
        info = dev.hello()
        assert info.flags == 3 and info.layout_id == 0
        assert dev.slot()["image_state"] == 2
        assert dev.nak(MsgType.BOOT) == ErrorCode.NO_IMAGE
    finally:
        dev.close()


def test_without_a_flash_file_there_is_no_bootloader():
    dev = Device(None)
    try:
        info = dev.hello()
        assert info.flags == 0 and info.cells_per_module * info.module_count == 1024
        assert dev.nak(MsgType.ENTER_BOOTLOADER, struct.pack("<I", ENTER_BOOTLOADER_KEY)) == ErrorCode.WRONG_MODE
        assert not dev.in_bootloader()
    finally:
        dev.close()


def test_the_library_rebuilds_when_the_bootloader_changes():
    """The library's digest covers every header of its include folders (latpanel.cbuild): the
    bootloader's are among them, and so are its sources."""
    from latpanel.sim.build import TARGET, target_files

    sources, include = target_files(TARGET)
    assert ROOT / "firmware" / "src" / "boot" in include and ROOT / "firmware" / "src" / "boot" / "lp_boot.c" in sources


def test_a_file_larger_than_the_flash_is_refused_everywhere(tmp_path):
    big = tmp_path / "big.bin"
    big.write_bytes(b"\xff" * (FLASH_FILE_SIZE + 1))
    with pytest.raises(UserError, match="larger than"):
        SimPanel(QUAD, flash_file=big)
    with pytest.raises(ValueError, match="larger than") as err:
        serial.serial_for_url(f"sim://{QUAD}?flash={big}")
    assert "\n" not in str(err.value)
    out = subprocess.run([sys.executable, "-m", "latpanel", "sim", "--layout", str(QUAD), "--flash-file", str(big)],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "larger than" in out.stderr, out.stderr
    assert big.stat().st_size == FLASH_FILE_SIZE + 1  # never truncated


def test_a_short_file_is_made_whole_and_kept(tmp_path):
    short = tmp_path / "short.bin"
    short.write_bytes(b"\x00" * 100)  # not a header: the board comes up in the bootloader
    with SimPanel(QUAD, flash_file=short) as panel:
        assert panel.in_bootloader
    data = short.read_bytes()
    assert data[:100] == b"\x00" * 100 and data[100:] == b"\xff" * (FLASH_FILE_SIZE - 100)


def test_sim_cli_with_a_new_flash_file_serves_the_bootloader_on_its_pty(tmp_path):
    flash = tmp_path / "cli.bin"
    snap = tmp_path / "dark.png"
    proc = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--layout", str(QUAD), "--flash-file",
                             str(flash), "--snapshot", str(snap)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready, "no pty path on stdout"
        path = proc.stdout.readline().strip()
        with serial.Serial(path, timeout=0.1) as port:
            port.write(b"\x00" + wire(Hello(1), 1))
            decoder, info = StreamDecoder(2048), None
            deadline = time.monotonic() + 20
            while info is None and time.monotonic() < deadline:
                for ev in decoder.feed(port.read(4096)):
                    if isinstance(ev, Packet) and ev.type == MsgType.INFO:
                        info = decode_packet(ev)
        assert info is not None and info.flags == 3
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert flash.stat().st_size == FLASH_FILE_SIZE
    import cv2

    picture = cv2.imread(str(snap))
    assert picture is not None
    # a dark panel: black cells, only the grey module borders drawn (no pixel with a colour)
    assert (picture == picture[..., :1]).all()


def test_copies_of_a_flash_file_are_independent_boards(updated, tmp_path):
    copy = tmp_path / "copy.bin"
    shutil.copyfile(updated, copy)
    with SimPanel(QUAD, flash_file=updated) as a, SimPanel(QUAD, flash_file=copy) as b:
        assert not a.in_bootloader and not b.in_bootloader


def test_flash_force_of_another_layouts_image_is_reported_by_info(updated, image, tmp_path):
    """`latpanel flash --force` of an image for hex256 onto the quad1024 simulator with a flash file:
    `latpanel info` then reports the image's layout id, as a board booted from that image would.
    The simulator still runs its built-in quad1024 program, so INFO's cells stay quad1024's and the
    panel keeps driving quad1024's wiring: only the id (and version) come from the record."""
    import json

    from latpanel.layout import load_layout

    hex_id = load_layout(str(ROOT / "hw_layouts" / "hex256.json")).layout_id
    img = read_image(image)
    assert f"{img.layout_id:08x}" != hex_id
    other = tmp_path / "hex256.lpfw"
    other.write_bytes(write_image(img.payload, img.board_id, int(hex_id, 16), img.firmware_version, img.load_address))
    port = f"sim://{QUAD}?speed=0&flash={updated}"

    def run_cli(*args):
        return subprocess.run([sys.executable, "-m", "latpanel", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)

    refused = run_cli("flash", str(other), "--port", port)
    assert refused.returncode == 2 and "--force" in refused.stderr
    forced = run_cli("flash", str(other), "--port", port, "--force")
    assert forced.returncode == 0, forced.stderr
    info = run_cli("info", "--port", port, "--json")
    assert info.returncode == 0, info.stderr
    reported = json.loads(info.stdout)
    assert reported["mode"] == "application" and reported["info"]["layout_id"] == hex_id
    assert reported["info"]["cells_per_module"] * reported["info"]["module_count"] == 1024  # the simulator's own
