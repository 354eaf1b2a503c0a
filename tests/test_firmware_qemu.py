"""The STM32F4 firmware, built by `make firmware`, in QEMU's netduinoplus2 (STM32F405): boots,
answers `latpanel info` over its USART1 (a pty), accepts one frame (ACK) and shows it (STATS).

Also checks the size goals (flash <= 48 KB, RAM <= 64 KB) for hex256 and quad1024. Every wait is
bounded; QEMU is killed at the end. Skipped only when qemu-system-arm is not installed."""
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from latpanel.protocol import StreamDecoder, decode_packet, wire
from latpanel.protocol.constants import PixelFormat
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.messages import Ack, Nak

ROOT = Path(__file__).resolve().parents[1]
QEMU = shutil.which("qemu-system-arm")
SUMMARY = re.compile(r"flash (\d+) B of 1024 KB, RAM (\d+) B of 128 KB")
FLASH_GOAL, RAM_GOAL = 48 * 1024, 64 * 1024


def make_firmware(layout: str) -> tuple[Path, int, int]:
    """Builds BOARD=stm32f4 for hw_layouts/<layout>.json: (elf, flash bytes, RAM bytes)."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "--no-print-directory", "firmware", "BOARD=stm32f4", f"LAYOUT=hw_layouts/{layout}.json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"make firmware failed:\n{r.stdout}\n{r.stderr}"
    m = SUMMARY.search(r.stdout)
    assert m, f"no flash/RAM summary in:\n{r.stdout}"
    elf = ROOT / "build" / "firmware" / f"stm32f4-{layout}" / "latpanel.elf"
    assert elf.is_file()
    return elf, int(m.group(1)), int(m.group(2))


def latpanel(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "latpanel", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("layout", ["hex256", "quad1024"])
def test_firmware_size_goals(layout):
    _, flash, ram = make_firmware(layout)
    assert flash <= FLASH_GOAL, f"{layout}: flash {flash} B over the {FLASH_GOAL} B goal"
    assert ram <= RAM_GOAL, f"{layout}: RAM {ram} B over the {RAM_GOAL} B goal"


class Qemu:
    """qemu-system-arm with the firmware and USART1 on a pty; output collected by a thread."""

    def __init__(self, elf: Path) -> None:
        self.proc = subprocess.Popen(
            [QEMU, "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-serial", "pty", "-kernel", str(elf)],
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


@pytest.fixture
def qemu_hex256():
    if QEMU is None:
        pytest.skip("qemu-system-arm is not installed (Debian package qemu-system-arm; `make setup` installs it)")
    elf, _, _ = make_firmware("hex256")
    q = Qemu(elf)
    try:
        yield q
    finally:
        q.stop()


def info_json(port: str) -> dict:
    r = latpanel("info", "--port", port, "--json", "--timeout", "10", timeout=30)
    assert r.returncode == 0, f"latpanel info failed ({r.returncode}): {r.stderr}"
    return json.loads(r.stdout)


def send_frame(port: str, info: dict, frame_id: int, cells: np.ndarray, timeout: float = 20):
    """Sends one frame (FRAME_DATA packets + PRESENT) and returns (its ACK, the PRESENT)."""
    packets = frame_packets(frame_id, cells, PixelFormat.RGB888, info["max_payload"])
    link = serial.serial_for_url(port, timeout=0.05, write_timeout=timeout)
    try:
        link.reset_input_buffer()
        link.write(b"\x00" + b"".join(wire(msg, 100 + k) for k, msg in enumerate(packets)))
        decoder = StreamDecoder(1024)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for event in decoder.feed(link.read(4096)):
                if not hasattr(event, "type") or event.type < 0x80:
                    continue
                msg = decode_packet(event)
                assert not isinstance(msg, Nak), f"the panel refused the frame: {msg}"
                if isinstance(msg, Ack) and msg.acked_type == packets[-1].TYPE:
                    return msg, packets[-1]
    finally:
        link.close()
    raise AssertionError(f"no ACK for PRESENT within {timeout} s")


def test_qemu_boots_answers_info_and_shows_a_frame(qemu_hex256):
    expected = latpanel("layout", "check", str(ROOT / "hw_layouts" / "hex256.json"), "--json")
    assert expected.returncode == 0, expected.stderr
    layout = json.loads(expected.stdout)

    port = qemu_hex256.pty()
    first = info_json(port)
    info, stats = first["info"], first["stats"]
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
