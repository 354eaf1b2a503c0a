"""The real STM32F4 binaries (`make firmware BOARD=stm32f4`, latpanel-full.bin) on the emulated
STM32F405 (latpanel.emu): the bootloader hands over to the application from reset, which answers
HELLO with the layout's id and the version lp_core.h names, and sleeps between interrupts (and
still answers at once); the clock falls back to the PLL on HSI
when the crystal never starts; a frame sent over USART1 comes out of the drive pins, decoded by the
pin board, as the frame through the CIE table; OE is never on while the latch or the address moves;
and `latpanel sim --board stm32f4` serves it on a pty that `latpanel info` reads. Expected values
come from the layout tool, the firmware's header and the protocol spec, not from the emulator."""
from __future__ import annotations

import json
import re
import select
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("unicorn")
if shutil.which("arm-none-eabi-gcc") is None:
    pytest.skip("arm-none-eabi-gcc not installed", allow_module_level=True)

from firmware_build import make_firmware  # noqa: E402

from latpanel.emu.panel import EmulatedPanel  # noqa: E402
from latpanel.protocol import Packet, StreamDecoder, decode_packet, wire  # noqa: E402
from latpanel.protocol.constants import PixelFormat  # noqa: E402
from latpanel.protocol.frames import frame_packets  # noqa: E402
from latpanel.protocol.messages import Ack, Hello, Info, Nak  # noqa: E402
from latpanel.sim.engine import CIE_LEVELS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HEX256 = ROOT / "hw_layouts" / "hex256.json"
BOARD_STM32F4 = 2  # protocol/SPEC.md INFO board_id
MS = 1_000_000  # ns


@pytest.fixture(scope="module")
def image() -> Path:
    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    return out / "latpanel-full.bin"


def layout_id() -> int:
    r = subprocess.run([sys.executable, "-m", "latpanel", "layout", "check", str(HEX256), "--json"],
                       capture_output=True, text=True, check=True)
    return int(json.loads(r.stdout)["layout_id"], 16)


def core_version() -> int:
    text = (ROOT / "firmware" / "src" / "lp_core.h").read_text()
    m = re.search(r"#define LP_FIRMWARE_VERSION \(\((\d+)u << 16\) \| \((\d+)u << 8\) \| (\d+)u\)", text)
    major, minor, patch = (int(g) for g in m.groups())
    return (major << 16) | (minor << 8) | patch


class Host:
    """The host end of USART1 on an EmulatedPanel, stepped in emulated time."""

    def __init__(self, panel: EmulatedPanel) -> None:
        self.panel = panel
        self.decoder = StreamDecoder(1024)
        self.seq = 0
        self.replies: list = []

    def send(self, *messages) -> None:
        data = b"".join(wire(m, (self.seq + k) & 0xFFFF) for k, m in enumerate(messages))
        self.seq += len(messages)
        self.panel.write(b"\x00" + data)

    def run(self, ns: int) -> None:
        self.panel.advance(ns)
        for event in self.decoder.feed(self.panel.read()):
            if isinstance(event, Packet):
                self.replies.append(decode_packet(event))

    def until(self, kind, ns_max: int, step_ns: int = MS, resend=None):
        for k in range(ns_max // step_ns):
            if resend is not None and k % 20 == 0:
                self.send(resend)
            self.run(step_ns)
            found = [r for r in self.replies if isinstance(r, kind)]
            if found:
                return found[-1]
        raise AssertionError(f"no {kind.__name__} within {ns_max / MS:.0f} ms: {self.replies[-5:]}")


def test_from_reset_the_bootloader_starts_the_application_which_answers_hello(image):
    panel = EmulatedPanel(HEX256, image)
    host = Host(panel)
    info = host.until(Info, 200 * MS, resend=Hello(host_version=1))
    assert info.board_id == BOARD_STM32F4
    assert info.layout_id == layout_id()
    assert info.firmware_version == core_version()
    assert info.flags & 0b01 and not info.flags & 0b10  # a bootloader present; the application answers
    assert not panel.in_bootloader
    rcc = panel.chip.rcc
    assert rcc.sysclk_hz() == 168_000_000 and rcc.pclk2_hz() == 84_000_000  # clock.c's tree from HSE


def test_with_nothing_to_do_the_application_sleeps_and_still_answers_at_once(image):
    panel = EmulatedPanel(HEX256, image)
    host = Host(panel)
    host.until(Info, 200 * MS, resend=Hello(host_version=1))
    m = panel.chip.machine
    t0, slept0 = m.now_ps, m.sleep_ps
    host.run(20 * MS)
    # main.c sleeps (WFI) between interrupts: the scan takes about a quarter of hex256's CPU
    # (bench/firmware.py), so an idle board sleeps well over half of the time
    assert (m.sleep_ps - slept0) / (m.now_ps - t0) > 0.5
    # asleep, a HELLO is still answered: the DMA puts its bytes in the ring, and the core reads
    # them when the scan's next slot end wakes it (within 3 ms: the packet is 20 bytes at 2 Mbaud,
    # 0.1 ms; a slot lasts at most 1 ms, drive.c's dark idle step; handling it takes microseconds)
    host.replies.clear()
    host.send(Hello(host_version=1))
    host.run(3 * MS)
    assert any(isinstance(r, Info) for r in host.replies), host.replies


def test_without_a_crystal_the_clock_falls_back_to_the_pll_on_hsi(image):
    panel = EmulatedPanel(HEX256, image, crystal=False)
    info = Host(panel).until(Info, 300 * MS, resend=Hello(host_version=1))
    assert info.board_id == BOARD_STM32F4
    # clock.c: no HSE -> PLL from HSI 16 MHz with M = 16, N = 336, P = 2: still 168 MHz
    assert panel.chip.rcc.sysclk_hz() == 168_000_000
    assert not panel.chip.rcc.read(0x04, 4) & (1 << 22)  # PLLCFGR.PLLSRC = HSI


def test_a_frame_comes_out_of_the_pins_as_the_frame_through_the_cie_table(image):
    panel = EmulatedPanel(HEX256, image)
    host = Host(panel)
    info = host.until(Info, 200 * MS, resend=Hello(host_version=1))
    rng = np.random.default_rng(7)
    cells = rng.integers(0, 256, size=(256, 3), dtype=np.uint8)
    cells[:8] = [[0, 0, 0], [255, 255, 255], [255, 0, 0], [0, 255, 0], [0, 0, 255], [1, 1, 1], [128, 128, 128],
                 [254, 254, 254]]
    host.replies.clear()
    host.send(*frame_packets(1, cells, PixelFormat.RGB888, info.max_payload))
    ack = None
    for _ in range(60):
        host.run(MS)
        assert not [r for r in host.replies if isinstance(r, Nak)], host.replies
        acks = [r for r in host.replies if isinstance(r, Ack) and r.frame_id == 1]
        if acks:
            ack = acks[-1]
            break
    assert ack is not None, f"no ACK for the frame: {host.replies[-5:]}"
    before = panel.refreshes
    for _ in range(40):  # two whole refreshes after the frame was taken
        host.run(MS)
        if panel.refreshes >= before + 2:
            break
    assert panel.refreshes >= before + 2, panel.stats()
    light = panel.perceived()
    depth = 8  # the displayed depth at the default settings (INFO max_bit_depth is the ceiling)
    expected = (CIE_LEVELS[cells.astype(int)] >> (16 - depth)) / ((1 << depth) - 1)
    # The pins' light is the on-time over the row's display time. The scan interrupt shifts the
    # next row while OE is off, so every slot is followed by a dark gap: the whole picture is
    # dimmed by one factor (the drive's duty), and within it every cell is its code's weight.
    duty = light[1, 0]  # the white cell
    print(f"drive duty: {duty:.4f} of the display time is lit at full white")
    assert 0.3 < duty <= 1.0
    assert np.abs(light - duty * expected).max() < 1.5 / ((1 << depth) - 1)
    stats = panel.chip.pins.stats()
    assert stats["latch_while_lit"] == 0 and stats["address_while_lit"] == 0 and stats["unknown_address"] == 0


def test_oe_on_times_are_the_bit_weights_and_each_row_is_lit_after_its_latch(image):
    """The pins of two refreshes (no frame: the on-times do not depend on the data): per row, after
    the address change, 8 OE pulses (the layout's bit_depth) of lsb_ns x 2^b, each the TIM3 ticks
    drive.c computes from it at the 84 MHz timer clock (clock.c's tree), rounded to the nearest
    tick; the pin trace starts a pulse at the CPU's write and ends it on the timer's tick grid, so
    one tick of tolerance. Every pulse follows a latch, and no latch or address change comes while
    OE is low."""
    layout = json.loads(HEX256.read_text())
    lsb_ns, depth = layout["drive"]["lsb_ns"], layout["drive"]["bit_depth"]
    tick_ns = 1e9 / 84_000_000
    panel = EmulatedPanel(HEX256, image)
    panel.advance(60 * MS)  # booted and scanning
    events = []
    panel.chip.machine.trace.on_pin(lambda port, pin, level, t: events.append((t, port, pin, level)))
    panel.advance(3 * MS)
    pulses, low_at, latched, lit_latch = [], None, False, []
    for t, port, pin, level in events:
        if (port, pin) == ("B", 1) and level:       # LAT rising
            assert low_at is None, "a latch while OE is low"
            latched = True
        elif port == "C":
            assert low_at is None, "an address change while OE is low"
        elif (port, pin) == ("B", 0):
            if level == 0:
                low_at = t
                lit_latch.append(latched)
                latched = False
            elif low_at is not None:
                pulses.append((t - low_at) / 1000)
                low_at = None
    assert len(pulses) >= 2 * 16 * depth and all(lit_latch)
    start = next(i for i in range(depth) if abs(pulses[i] - lsb_ns) < 2 * tick_ns)  # a row's first plane
    for i, ns in enumerate(pulses[start:start + 2 * 16 * depth]):
        want = round(lsb_ns * 2 ** (i % depth) / tick_ns) * tick_ns
        assert abs(ns - want) <= tick_ns, f"pulse {i}: {ns:.1f} ns, plane {i % depth} wants {want:.1f} ns"


def test_latpanel_sim_board_stm32f4_serves_the_binary_on_a_pty_for_latpanel_info(image, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "latpanel", "sim", "--board", "stm32f4", "--image", str(image),
                             "--layout", str(HEX256), "--speed", "0", "--duration", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready, "latpanel sim printed no pty path"
        pty = proc.stdout.readline().strip()
        assert pty.startswith("/dev/"), (pty, proc.stderr.read() if proc.poll() is not None else "")
        r = subprocess.run([sys.executable, "-m", "latpanel", "info", "--port", pty, "--json", "--timeout", "20"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        info = json.loads(r.stdout)["info"]
        assert info["board_id"] == BOARD_STM32F4 and int(info["layout_id"], 16) == layout_id()
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def test_a_truncated_image_is_one_line_and_exit_2(image, tmp_path):
    cut = tmp_path / "cut.bin"
    cut.write_bytes(image.read_bytes()[:2])
    r = subprocess.run([sys.executable, "-m", "latpanel", "sim", "--board", "stm32f4", "--image", str(cut),
                        "--layout", str(HEX256)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "cut.bin" in r.stderr, r.stderr


def test_a_sim_url_runs_the_emulated_chip_and_refuses_a_chip_it_does_not_have(image):
    import serial

    import latpanel.sim.serial_url  # noqa: F401  (registers sim://)

    port = serial.serial_for_url(f"sim://{HEX256}?chip=stm32f4&image={image}&speed=0", timeout=0.05)
    try:
        decoder, info = StreamDecoder(1024), None
        for k in range(200):
            if k % 20 == 0:
                port.write(b"\x00" + wire(Hello(host_version=1), k))
            for event in decoder.feed(port.read(4096)):
                if isinstance(event, Packet) and isinstance(decode_packet(event), Info):
                    info = decode_packet(event)
            if info is not None:
                break
        assert info is not None and info.board_id == BOARD_STM32F4
        assert type(port.runner.panel).__name__ == "EmulatedPanel"
    finally:
        port.close()
    with pytest.raises(ValueError, match="chip"):
        serial.serial_for_url(f"sim://{HEX256}?chip=stm32h7&image={image}")


def test_a_main_loop_that_hangs_is_reset_by_the_watchdog_and_the_bootloader_answers(image):
    """system.c starts the IWDG at the first kick (PR /64, RLR 4095: 4096 * 64 / 32 kHz = 8.19 s,
    RM0090 19.3); the main loop kicks it. Made to hang (lp_core_poll patched to CPSID I; B .), the
    chip must reset by itself with IWDGRSTF set (RM0090 7.3.21), and come up answering again."""
    elf = image.with_name("latpanel.elf")
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    poll = int(next(line.split()[0] for line in nm.splitlines() if line.endswith(" lp_core_poll")), 16)
    panel = EmulatedPanel(HEX256, image)
    host = Host(panel)
    host.until(Info, 200 * MS, resend=Hello(host_version=1))
    machine = panel.chip.machine
    machine.load_flash(poll - 0x08000000, bytes([0x72, 0xB6, 0xFE, 0xE7]))  # cpsid i; b .
    hung_at = panel.now_ns
    iwdg_flag = 1 << 29
    for _ in range(100):
        panel.advance(100 * MS)
        if panel.chip.rcc.read(0x74, 4) & iwdg_flag:  # RCC_CSR.IWDGRSTF
            break
    assert panel.chip.rcc.read(0x74, 4) & iwdg_flag, "no watchdog reset within 10 s"
    reset_after_s = (panel.now_ns - hung_at) / 1e9
    assert 8.19 - 0.2 <= reset_after_s <= 8.19 + 0.2, reset_after_s
    # after the reset the bootloader decides again: the patched application no longer matches the
    # CRC in its record (SPEC section 8), so it is not started, and the bootloader answers
    host.replies.clear()
    info = host.until(Info, 200 * MS, resend=Hello(host_version=1))
    assert panel.in_bootloader and info.flags & 0b10


def test_the_flash_file_holds_the_chip_s_flash_at_every_moment(image, tmp_path):
    """Created from the image, and written through on every erase and program: what a killed
    process leaves is what the chip's flash held, as after a power cut."""
    flash = tmp_path / "chip.flash"
    panel = EmulatedPanel(HEX256, image, flash_file=flash)
    data = image.read_bytes()
    assert flash.read_bytes()[:len(data)] == data and flash.stat().st_size == 1024 * 1024
    m = panel.chip.machine
    m.load_flash(0x60000, b"\x12\x34")  # what an erase or a programmed byte does to the array
    assert flash.read_bytes()[0x60000:0x60002] == b"\x12\x34"  # before any close
    panel.close()
    again = EmulatedPanel(HEX256, None, flash_file=flash)  # an existing file needs no image
    assert bytes(again.chip.machine.flash_bytes()[0x60000:0x60002]) == b"\x12\x34"
    again.close()
