"""What a power cut during a firmware update IS on the emulated STM32F405, for the tests and the
bench that cut one (tests/test_emu_update.py, bench/emu_power_cuts.py).

A power cut at emulated instant t is a board powered up again from the flash as it was at t: every
erase and program that had ended by t applied, and one in progress at t leaves its bytes undefined
(RM0090 3.6 says only that they "are not guaranteed"): an erase in progress fills its sector with
random bytes, a program in progress ANDs random bits into its word. RAM, the peripherals and the
CPU start from their power-on state.

    update = record_update(layout, flash_file, newer_lpfw, board_image=full_bin)  # one update, its log
    for t_ps, flash in random_cuts(update, 100, random.Random(1913)):
        ...write flash to a file...; info = info_at_power_up(that_file, layout)

The update is recorded once (the FLASH interface model's operation log, in emulated time) and the
cut instants are drawn uniformly over it with margins before the first and after the last
operation, so they fall before, in and after the window in which the board has no bootable image.
"""
from __future__ import annotations

import os
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import RuntimeFailure
from ..flash.image import FirmwareImage, read_image, write_image
from ..protocol import Packet, StreamDecoder, decode_packet, wire
from ..protocol.messages import Hello, Info

# (kind, offset, size, value, start_ps, end_ps): "erase" or "program", the value ANDed in little-endian
# (latpanel.emu.stm32f4.flash_if's on_operation)
FlashOperation = tuple[str, int, int, int, int, int]
CUT_MARGIN = 10  # cuts fall up to 1/CUT_MARGIN of the operations' span before the first and after the last
MS = 1_000_000  # ns


@dataclass
class RecordedUpdate:
    before: bytes                 # the chip's flash when the update started
    operations: list[FlashOperation]  # every erase and program the update queued, in emulated time
    summary: dict                 # what the Updater returned (latpanel flash --json's summary)
    emulated_s: float             # the board's emulated time at the end (from its power-up)


def newer_image(built: FirmwareImage, extra: int = 12 * 1024) -> bytes:
    """An image one version newer than `built` whose payload has `extra` more bytes (a fixed
    pattern): the sectors past the first one differ, so an update to it really erases and writes."""
    payload = bytes(built.payload) + bytes((i * 7 + 3) & 0xFF for i in range(extra))
    return write_image(payload, built.board_id, built.layout_id, built.firmware_version + 1, built.load_address)


def sim_url(layout: str | os.PathLike, flash_file: str | os.PathLike,
            board_image: str | os.PathLike | None = None) -> str:
    """The sim:// port of an emulated board on `flash_file` (created from board_image when given)."""
    url = f"sim://{layout}?chip=stm32f4&speed=0&flash={flash_file}"
    return url + (f"&image={board_image}" if board_image is not None else "")


def record_update(layout: str | os.PathLike, flash_file: str | os.PathLike, image: str | os.PathLike, *,
                  board_image: str | os.PathLike | None = None) -> RecordedUpdate:
    """One `latpanel flash IMAGE` run in-process (the CLI's Updater, on the board's clock) over the
    sim:// port of a board on flash_file: the flash before it, the FLASH interface's operations and
    the summary. A failed update raises what the Updater raises (RuntimeFailure, UserError)."""
    import serial

    from ..flash.update import Updater
    from ..sim import serial_url  # noqa: F401  (registers sim://)

    update = read_image(Path(image).read_bytes())
    port = serial.serial_for_url(sim_url(layout, flash_file, board_image), baudrate=2_000_000, timeout=0.002)
    operations: list[FlashOperation] = []
    try:
        runner = port.runner
        chip = runner.panel.chip
        before = bytes(chip.machine.flash_bytes())
        chip.flash_if.on_operation = lambda *op: operations.append(op)
        updater = Updater(port, update, name=Path(image).name, port_name="sim",
                          clock=lambda: runner.now_ns / 1e9, warn=lambda line: None)
        summary = updater.run()
        emulated_s = runner.now_ns / 1e9
    finally:
        port.close()
    return RecordedUpdate(before, operations, summary, emulated_s)


def flash_at(before: bytes, ops: list[FlashOperation], t_ps: int, rng: random.Random) -> bytes:
    """The flash as a power cut at emulated instant t_ps leaves it: `before` with every operation
    that ended by t_ps applied, and the bytes of one in progress at t_ps undefined (RM0090 3.6:
    "not guaranteed"), drawn from rng: an erase fills its sector with random bytes, a program ANDs
    random bits into its word (flash only clears bits). Operations not yet started change nothing."""
    flash = bytearray(before)
    for kind, offset, size, value, start, end in ops:
        if end <= t_ps:
            if kind == "erase":
                flash[offset:offset + size] = b"\xff" * size
            else:
                for i in range(size):
                    flash[offset + i] &= (value >> (8 * i)) & 0xFF
        elif start <= t_ps:  # cut while it ran: the bytes it touches are undefined
            if kind == "erase":
                flash[offset:offset + size] = rng.randbytes(size)
            else:
                for i in range(size):
                    flash[offset + i] &= rng.randrange(256)
    return bytes(flash)


def cut_window(ops: list[FlashOperation]) -> tuple[int, int]:
    """[first, last) in ps from which cut instants are drawn: the operations' span widened by
    1/CUT_MARGIN of it on each side (cuts before the update touches the flash and after it is done)."""
    first, last = min(op[4] for op in ops), max(op[5] for op in ops)
    margin = (last - first) // CUT_MARGIN
    return first - margin, last + margin


def random_cuts(update: RecordedUpdate, count: int, rng: random.Random) -> Iterator[tuple[int, bytes]]:
    """count power cuts of the update: (instant in ps, the flash it leaves), the instant uniform over
    cut_window, the undefined bytes from the same rng (a seed gives the same cuts)."""
    lo, hi = cut_window(update.operations)
    for _ in range(count):
        t = rng.randrange(lo, hi)
        yield t, flash_at(update.before, update.operations, t, rng)


def power_up(flash_file: str | os.PathLike, layout: str | os.PathLike, within_ms: int = 400) -> tuple[Info | None, int]:
    """Power up a board on the flash file and HELLO it every 50 ms until it answers INFO:
    (the INFO, or None when none came within within_ms of emulated time; emulated ns run)."""
    from .panel import EmulatedPanel

    panel = EmulatedPanel(layout, flash_file=flash_file)
    decoder = StreamDecoder(1024)
    try:
        for k in range(within_ms // 10):
            if k % 5 == 0:  # a board that is still booting drops what came early: ask again
                panel.write(b"\x00" + wire(Hello(host_version=1), k))
            panel.advance(10 * MS)
            for event in decoder.feed(panel.read()):
                if isinstance(event, Packet):
                    msg = decode_packet(event)
                    if isinstance(msg, Info):
                        return msg, panel.now_ns
        return None, panel.now_ns
    finally:
        panel.close()


def info_at_power_up(flash_file: str | os.PathLike, layout: str | os.PathLike, within_ms: int = 400) -> Info:
    """The INFO a board powered up on the flash file answers; RuntimeFailure when it does not
    within within_ms of emulated time."""
    info, _ = power_up(flash_file, layout, within_ms)
    if info is None:
        raise RuntimeFailure(f"no INFO within {within_ms} ms of power-up on {flash_file}")
    return info
