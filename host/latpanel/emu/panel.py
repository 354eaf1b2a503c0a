"""The emulated STM32F4 board behind the software panel's interface (latpanel.sim.engine.SimPanel's
methods), so that everything built on SimPanel works on it unchanged: the link model and worker
thread (sim.runner), the pty, `sim://`, recordings, snapshots and video (sim.output).

    p = EmulatedPanel("hw_layouts/quad1024.json", image="build/firmware/stm32f4-quad1024/latpanel-full.bin")
    p.write(wire_bytes); p.advance(2_000_000); replies = p.read()

The chip's flash holds `image` written at 0x08000000 over an erased chip (what `st-flash write
latpanel-full.bin 0x08000000` does), or, with `flash_file`, the file's 1 MB (created from the
image when missing; every erase and every programmed byte is written through to it at once, so a
killed process leaves the file as a power cut leaves a chip). USART1 is the link: host bytes go into
its receiver at the baud rate the firmware programmed, its transmitter's bytes come back; the
board's USB device is `usb_device()` (latpanel.emu.usb), the other link the firmware serves. The
light is the pin board's (latpanel.emu.board.PinBoard): decoded from the drive pins the models
trace, integrated over emulated time.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..flash.stm32f4_map import BOOT_SIZE
from .machine import FLASH_BASE, FLASH_SIZE, Fault

BOOT_SECTOR_END = BOOT_SIZE  # sectors 0-1: the bootloader (stm32f4_memory.ld, latpanel.flash.stm32f4_map)


def read_image(path: str | os.PathLike) -> bytes:
    """A flash image for 0x08000000: UserError (one line) when it is missing, empty or larger than
    the flash."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"image {path}: no such file")
    data = p.read_bytes()
    if not data:
        raise UserError(f"image {path}: empty")
    if len(data) > FLASH_SIZE:
        raise UserError(f"image {path}: {len(data)} bytes, larger than the 1 MB flash")
    vectors = int.from_bytes(data[:4], "little"), int.from_bytes(data[4:8], "little")
    if not (0x20000000 <= vectors[0] <= 0x20020000 and FLASH_BASE <= (vectors[1] & ~1) < FLASH_BASE + len(data)):
        raise UserError(f"image {path}: does not start with a vector table for 0x08000000 "
                        f"(initial SP 0x{vectors[0]:08x}, reset 0x{vectors[1]:08x}): use latpanel-full.bin")
    return data


class EmulatedPanel:
    """One emulated board for a layout, running `image` (or the flash file)."""

    def __init__(self, layout_path: str | os.PathLike, image: str | os.PathLike | None = None, *,
                 flash_file: str | os.PathLike | None = None, crystal: bool = True) -> None:
        from .stm32f4.chip import Chip

        self.layout_path = str(layout_path)
        self.flash_file = None if flash_file is None else Path(flash_file)
        contents = self._flash_contents(image)
        self.chip = Chip(self.layout_path, crystal=crystal)
        self.board = self.chip.pins.board  # the board description (cells, channels, ...)
        self._flash_fd = None
        if self.flash_file is not None:
            self._flash_fd = os.open(self.flash_file, os.O_RDWR | os.O_CREAT, 0o644)
            view = self.chip.machine.flash_bytes()
            self.chip.machine.on_flash_change = \
                lambda offset, size: os.pwrite(self._flash_fd, bytes(view[offset:offset + size]), offset)
        self.chip.machine.load_flash(0, contents)
        self._callbacks: list[Callable[[int, int | None], None]] = []
        self._refreshes = 0
        self._done_refreshes: list[int] = []  # completed during a run slice, reported after it
        self.chip.pins.on_refresh(lambda index, _t_ps: self._done_refreshes.append(index))
        self._closed = False
        self.chip.machine.reset()

    def _flash_contents(self, image) -> bytes:
        f = self.flash_file
        if f is not None and (f.is_dir() or (f.exists() and not f.is_file()) or not f.parent.is_dir()):
            raise UserError(f"flash file {f}: " + ("is a directory" if f.is_dir() else
                                                   "not a regular file" if f.exists() else
                                                   f"no directory {f.parent}"))
        if self.flash_file is not None and self.flash_file.exists():
            data = self.flash_file.read_bytes()
            if len(data) > FLASH_SIZE:
                raise UserError(f"flash file {self.flash_file}: {len(data)} bytes, larger than the 1 MB flash")
            return data + b"\xff" * (FLASH_SIZE - len(data))
        if image is None:
            raise UserError("the emulated board needs --image (latpanel-full.bin) or an existing --flash-file")
        data = read_image(image)
        return data + b"\xff" * (FLASH_SIZE - len(data))

    def _check(self) -> None:
        if self._closed:
            raise ValueError("the EmulatedPanel is closed")

    # --- link
    def write(self, data: bytes) -> None:
        self._check()
        self.chip.link_in(bytes(data))

    def read(self) -> bytes:
        self._check()
        return self.chip.link_out()

    # --- time
    def advance(self, ns: int) -> None:
        """Runs the firmware for ns of emulated time. A fault of the firmware (an access to no
        memory, a lock-up) ends the board as it would a chip: the machine stops, and advance
        raises RuntimeError naming it."""
        self._check()
        if ns < 0:
            raise ValueError("ns must not be negative")
        m = self.chip.machine
        target = m.now_ps + int(ns) * 1000
        try:
            while m.now_ps < target:
                m.run_slice(target)
                self.chip.pins.settle(m.delivered_ps)
                self._report_refreshes()
        except Fault as exc:
            raise RuntimeError(f"the emulated STM32F4 stopped: {exc}") from None

    def _report_refreshes(self) -> None:
        done, self._done_refreshes = self._done_refreshes, []
        for index in done:
            self._refreshes = index
            for cb in list(self._callbacks):
                cb(index, None)

    @property
    def now_ns(self) -> int:
        return self.chip.machine.now_ps // 1000

    @property
    def in_bootloader(self) -> bool:
        pc = self.chip.pc()
        return (pc & ~FLASH_BASE if pc >= FLASH_BASE else pc) < BOOT_SECTOR_END

    # --- picture
    def perceived(self) -> np.ndarray:
        self._check()
        return self.chip.pins.perceived()

    def perceived_uint8(self) -> np.ndarray:
        return self.chip.pins.perceived_uint8()

    @property
    def refreshes(self) -> int:
        return self._refreshes

    def on_refresh(self, callback: Callable[[int, int | None], None]) -> Callable[[], None]:
        """callback(refresh_index, None) after each complete refresh of the pin board (the
        firmware's shown frame id is not visible from the pins)."""
        from ..sim.engine import add_callback

        return add_callback(self._callbacks, callback)

    def stats(self) -> dict:
        self._check()
        pins = self.chip.pins.stats()
        m = self.chip.machine
        return {
            "frames_shown": None, "crc_failures_seen": None, "shown_frame_id": None, "shown_frame_crc": None,
            "refresh_hz": pins.get("refresh_hz", 0.0), "violations": pins.get("violations", 0),
            "refreshes": pins.get("refreshes", 0), "incomplete_refreshes": pins.get("incomplete_refreshes", 0),
            "now_ns": self.now_ns, "pulses": pins.get("pulses", 0),
            "instructions": m.instructions, "exceptions": m.exceptions_taken,
            "usart_rx_lost": self.chip.usart_rx_lost(), "link_unread": self.chip.link_backlog(),
        }

    # --- USB
    def usb_device(self):
        """The board's USB device (OTG_FS on PA11/PA12) as a host controller sees it, for the USB/IP
        server: latpanel.emu.usb.EmulatedUsbDevice, a latpanel.usbip.backend.UsbDeviceBackend. Each
        call is a fresh attachment (the host resets and enumerates it); its calls run the firmware
        in emulated time, and are made with the caller's lock held, like advance()."""
        self._check()
        from .usb import EmulatedUsbDevice

        return EmulatedUsbDevice(self)

    def reset(self) -> None:
        """Power cycle: every model and the CPU from reset; flash kept, RAM kept (a reset pin)."""
        self._check()
        self.chip.machine.reset()

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        if self._flash_fd is not None:
            os.close(self._flash_fd)
            self._flash_fd = None
        self._closed = True

    def __enter__(self) -> EmulatedPanel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
