"""The simulator engine from Python: the real firmware core with a virtual board, via ctypes.

    p = SimPanel("hw_layouts/quad1024.json")   # builds the library for the layout on first use
    p.write(wire_bytes); p.advance(2_000_000); replies = p.read()
    p.perceived()         # (cells, 3) float64 in [0, 1]: lit time / full scale, last complete refresh
    p.perceived_uint8()   # the same through the inverse of the default CIE 1931 lightness table

The firmware is built for `layout_path` (its lp_layout.h); the virtual board is described by
`board_layout_path` (default: the same file) through latpanel.sim.board, independently of the
firmware's tables, so a board whose wiring differs from what the firmware was built for shows a
wrong picture, as hardware would. Everything runs on virtual time: nothing happens between calls.
See simulator/lpsim.h and simulator/virtual_board.h for the time and light model.

With `flash_file` the host port keeps its flash in that file and the board has a bootloader: power
on goes through the host port's boot ROM, and the bootloader logic (protocol/SPEC.md section 8:
erase, write, verify, which image to boot, the INFO it reports) runs for real on the file, while
the program it starts is the library's built-in application. A missing file is created erased (a
board with a bootloader and no application: it comes up in the bootloader). `in_bootloader` tells
which program runs; in the bootloader nothing is scanned (the panel is dark).

The firmware keeps static state, so each live SimPanel needs its own copy of the library: the
first one of a layout loads the library from the cache (latpanel.sim.build), further ones (while
the first is open) load a private temporary copy. One thread at a time per SimPanel.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import UserError
from .board import BoardDescription, board_from_layout
from .build import sim_library

NS_PER_BIT = 48  # the host firmware's shift clock: 21 MHz SPI (ports/host/main.c)
# Host -> device bytes are fed in while at most this much virtual time passes between top-ups.
FEED_STEP_NS = 100_000
# The host port's flash (LP_HOST_FLASH_SIZE: the sizes of the STM32F4's sectors 1-11, protocol/SPEC.md
# section 8).
FLASH_FILE_SIZE = 1008 * 1024


def add_callback(callbacks: list, callback) -> Callable[[], None]:
    """Append callback to the list; returns the function that takes it out again."""
    callbacks.append(callback)

    def remove() -> None:
        if callback in callbacks:
            callbacks.remove(callback)

    return remove


def check_flash_file(path: str | os.PathLike) -> None:
    """UserError (one line) unless path can be a flash file: missing (it will be created erased), or
    a regular file of at most FLASH_FILE_SIZE bytes (a shorter one reads as erased past its end)."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f"flash file {path}: is a directory")
    if p.exists():
        if not p.is_file():
            raise UserError(f"flash file {path}: not a regular file")
        size = p.stat().st_size
        if size > FLASH_FILE_SIZE:
            raise UserError(f"flash file {path}: {size} bytes, larger than the host port's flash ({FLASH_FILE_SIZE} bytes)")
    elif not p.parent.is_dir():
        raise UserError(f"flash file {path}: no directory {p.parent}")


def cie_level(v: int) -> int:
    """The firmware's default lookup table (lp_color_cie): CIE 1931 lightness of v / 255 as a
    16-bit level, with the same exact integer rounding."""
    if 100 * v > 2040:
        t = 100 * v + 4080
        den = 29580 ** 3
        return (t ** 3 * 65535 + den // 2) // den
    num, den = 65535 * 100 * 27 * v, 255 * 24389
    return (num + den // 2) // den


CIE_LEVELS = np.array([cie_level(v) for v in range(256)], dtype=np.int64)
CIE_LIGHT = CIE_LEVELS / 65535.0  # relative light of each input value, 0 ... 1


def inverse_cie(light: np.ndarray) -> np.ndarray:
    """The input value (uint8) whose default-table light is nearest to each relative light."""
    x = np.clip(np.asarray(light, dtype=np.float64), 0.0, 1.0)
    hi = np.clip(np.searchsorted(CIE_LIGHT, x), 1, 255)
    lo = hi - 1
    pick = np.where(np.abs(CIE_LIGHT[hi] - x) < np.abs(x - CIE_LIGHT[lo]), hi, lo)
    return pick.astype(np.uint8)


class _Stats(ctypes.Structure):
    _fields_ = [
        ("now_ns", ctypes.c_uint64), ("refreshes", ctypes.c_uint64), ("incomplete_refreshes", ctypes.c_uint64),
        ("last_refresh_ns", ctypes.c_uint64), ("pulses", ctypes.c_uint64), ("lit_ns", ctypes.c_uint64),
        ("drive_violations", ctypes.c_uint32), ("board_violations", ctypes.c_uint32),
        ("frames_received", ctypes.c_uint32), ("frames_shown", ctypes.c_uint32), ("frames_dropped", ctypes.c_uint32),
        ("crc_errors", ctypes.c_uint32), ("frame_crc_errors", ctypes.c_uint32), ("framing_errors", ctypes.c_uint32),
        ("naks_sent", ctypes.c_uint32), ("refresh_hz_x100", ctypes.c_uint32), ("shown_frame_crc", ctypes.c_uint32),
        ("shown_frame_id", ctypes.c_uint16), ("bit_depth", ctypes.c_uint8), ("brightness", ctypes.c_uint8),
        ("flags", ctypes.c_uint8), ("credits", ctypes.c_uint8),
        ("draw_ma", ctypes.c_uint32), ("budget_ma", ctypes.c_uint32),
    ]


_loaded_lock = threading.Lock()
_loaded: set[str] = set()  # library files held by a live SimPanel


class SimPanel:
    """One simulated panel: firmware for layout_path on a board described by board_layout_path,
    with its flash in flash_file (a board with a bootloader) or in memory (none)."""

    def __init__(self, layout_path: str | os.PathLike, board_layout_path: str | os.PathLike | None = None,
                 flash_file: str | os.PathLike | None = None) -> None:
        self.layout_path = str(layout_path)
        self.board_layout_path = str(board_layout_path if board_layout_path is not None else layout_path)
        self.flash_file = None if flash_file is None else str(flash_file)
        if self.flash_file is not None:
            check_flash_file(self.flash_file)
        self.board: BoardDescription = board_from_layout(self.board_layout_path)
        lib_file = sim_library(layout_path)
        self._tmpdir = None
        with _loaded_lock:
            if str(lib_file) in _loaded:
                self._tmpdir = tempfile.TemporaryDirectory(prefix="lpsim-")
                copy = Path(self._tmpdir.name) / "liblpsim.so"
                shutil.copyfile(lib_file, copy)
                self._lib_file = str(copy)
            else:
                self._lib_file = str(lib_file)
            _loaded.add(self._lib_file)
        self._lib = lib = ctypes.CDLL(self._lib_file)
        self._declare(lib)
        b = self.board
        fw = (lib.lpsim_fw_rows(), lib.lpsim_fw_row_bits(), lib.lpsim_fw_cells())
        if fw != (b.rows, b.row_bits, b.cells):
            self._release()
            raise ValueError(f"the board of {self.board_layout_path} ({b.rows} rows of {b.row_bits} bits, {b.cells} cells) "
                             f"does not fit the firmware for {self.layout_path} ({fw[0]} rows of {fw[1]} bits, {fw[2]} cells)")
        assert lib.lpsim_flash_size() == FLASH_FILE_SIZE, "FLASH_FILE_SIZE is not the library's flash size"
        flash = None if self.flash_file is None else os.fsencode(self.flash_file)
        if lib.lpsim_flash_file(flash) != 0:
            self._release()
            raise UserError(f"flash file {self.flash_file}: cannot be opened or created as the host port's flash")
        self._row_of_address = np.ascontiguousarray(b.row_of_address, dtype=np.int32)
        self._target = b.target
        i32p = ctypes.POINTER(ctypes.c_int32)
        rc = lib.lpsim_create(NS_PER_BIT, b.rows, b.row_bits, b.cells, b.channels, len(self._row_of_address),
                              self._row_of_address.ctypes.data_as(i32p), self._target.ctypes.data_as(i32p))
        if rc != 0:
            lib.lpsim_flash_file(None)
            self._release()
            raise ValueError(f"the simulator refused the board description of {self.board_layout_path}")
        self.layout_id = lib.lpsim_fw_layout_id()
        self._pending = bytearray()  # host -> device bytes the link queue did not take yet
        self._callbacks: list[Callable[[int, int | None], None]] = []
        self._perceived = np.zeros(b.cells * b.channels, dtype=np.float64)
        self._closed = False

    @staticmethod
    def _declare(lib) -> None:
        u8p, f64p, i32p = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int32)
        for name in ("lpsim_fw_layout_id", "lpsim_fw_cells", "lpsim_fw_rows", "lpsim_fw_row_bits"):
            getattr(lib, name).restype = ctypes.c_uint32
            getattr(lib, name).argtypes = []
        lib.lpsim_flash_file.restype = ctypes.c_int
        lib.lpsim_flash_file.argtypes = [ctypes.c_char_p]
        lib.lpsim_flash_size.restype = ctypes.c_uint32
        lib.lpsim_flash_size.argtypes = []
        lib.lpsim_in_bootloader.restype = ctypes.c_int
        lib.lpsim_in_bootloader.argtypes = []
        lib.lpsim_create.restype = ctypes.c_int
        lib.lpsim_create.argtypes = [ctypes.c_uint32] * 6 + [i32p, i32p]
        lib.lpsim_reset.restype = None
        lib.lpsim_destroy.restype = None
        lib.lpsim_write.restype = ctypes.c_size_t
        lib.lpsim_write.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.lpsim_read.restype = ctypes.c_size_t
        lib.lpsim_read.argtypes = [u8p, ctypes.c_size_t]
        lib.lpsim_unread.restype = ctypes.c_size_t
        lib.lpsim_advance_to.restype = ctypes.c_int
        lib.lpsim_advance_to.argtypes = [ctypes.c_uint64, ctypes.c_int]
        lib.lpsim_now_ns.restype = ctypes.c_uint64
        lib.lpsim_perceived.restype = ctypes.c_size_t
        lib.lpsim_perceived.argtypes = [f64p, ctypes.c_size_t]
        lib.lpsim_refreshes.restype = ctypes.c_uint64
        lib.lpsim_last_refresh_frame_id.restype = ctypes.c_int32
        lib.lpsim_stats.restype = None
        lib.lpsim_stats.argtypes = [ctypes.POINTER(_Stats)]

    def _check(self) -> None:
        if self._closed:
            raise ValueError("the SimPanel is closed")

    # --- link
    def write(self, data: bytes) -> None:
        """Host -> device bytes (queued; the firmware reads them as virtual time passes)."""
        self._check()
        self._pending += bytes(data)
        self._feed()

    def _feed(self) -> None:
        if self._pending:
            n = self._lib.lpsim_write(bytes(self._pending), len(self._pending))
            del self._pending[:n]

    def read(self) -> bytes:
        """Device -> host bytes available now."""
        self._check()
        out = bytearray()
        buf = (ctypes.c_uint8 * 65536)()
        while True:
            n = self._lib.lpsim_read(buf, len(buf))
            if n == 0:
                return bytes(out)
            out += bytes(buf[:n])

    # --- time
    def advance(self, ns: int) -> None:
        """Runs the firmware and the scan for ns of virtual time."""
        self._check()
        if ns < 0:
            raise ValueError("ns must not be negative")
        lib = self._lib
        target = lib.lpsim_now_ns() + int(ns)
        stop = 1 if self._callbacks else 0
        while lib.lpsim_now_ns() < target:
            step_to = target
            if self._pending:
                self._feed()
                step_to = min(target, lib.lpsim_now_ns() + FEED_STEP_NS)
            if lib.lpsim_advance_to(step_to, stop):
                index = lib.lpsim_refreshes()
                frame = lib.lpsim_last_refresh_frame_id()
                for cb in list(self._callbacks):
                    cb(index, None if frame < 0 else frame)
        self._feed()

    @property
    def now_ns(self) -> int:
        return int(self._lib.lpsim_now_ns())

    @property
    def in_bootloader(self) -> bool:
        """True while the bootloader runs (only with a flash file): no scan, a dark panel."""
        self._check()
        return bool(self._lib.lpsim_in_bootloader())

    # --- picture
    def perceived(self) -> np.ndarray:
        """(cells, 3) float64 in [0, 1], logical cell order: the last complete refresh's light."""
        self._check()
        out = np.empty(self.board.cells * self.board.channels, dtype=np.float64)
        n = self._lib.lpsim_perceived(out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), out.size)
        if n != out.size:
            out[:] = 0.0
        return out.reshape(self.board.cells, self.board.channels)

    def perceived_uint8(self) -> np.ndarray:
        """(cells, 3) uint8: the perceived light through the inverse of the default CIE 1931
        lightness table, so a frame sent with the default table reads back as itself within the
        table's rounding at the displayed bit depth."""
        return inverse_cie(self.perceived())

    @property
    def refreshes(self) -> int:
        return int(self._lib.lpsim_refreshes())

    def on_refresh(self, callback: Callable[[int, int | None], None]) -> Callable[[], None]:
        """callback(refresh_index, frame_id or None) after each complete refresh, called from
        advance(); inside it, perceived() is that refresh's picture and now_ns its end.
        refresh_index counts from 1; frame_id is the firmware's shown frame id at the refresh's
        start (0xFFFF: a test pattern), None before any frame was shown. Returns a function that
        removes the callback (an extra)."""
        return add_callback(self._callbacks, callback)

    def stats(self) -> dict:
        self._check()
        s = _Stats()
        self._lib.lpsim_stats(ctypes.byref(s))
        return {
            "frames_shown": s.frames_shown,
            "crc_failures_seen": s.crc_errors + s.framing_errors,
            "shown_frame_id": s.shown_frame_id,
            "shown_frame_crc": s.shown_frame_crc,
            "refresh_hz": 1e9 / s.last_refresh_ns if s.last_refresh_ns else 0.0,
            "violations": s.drive_violations + s.board_violations,
            # details
            "refreshes": s.refreshes,
            "incomplete_refreshes": s.incomplete_refreshes,
            "now_ns": s.now_ns,
            "pulses": s.pulses,
            "lit_ns": s.lit_ns,
            "drive_violations": s.drive_violations,
            "board_violations": s.board_violations,
            "frames_received": s.frames_received,
            "frames_dropped": s.frames_dropped,
            "crc_errors": s.crc_errors,
            "frame_crc_errors": s.frame_crc_errors,
            "framing_errors": s.framing_errors,
            "naks_sent": s.naks_sent,
            "firmware_refresh_hz": s.refresh_hz_x100 / 100.0,
            "bit_depth": s.bit_depth,
            "brightness": s.brightness,
            "flags": s.flags,
            "credits": s.credits,
            # the firmware's estimate of what the frame on the LEDs draws (after brightness and the
            # power cap) and the budget it is limited to: lp_display_status, not in STATS
            "draw_ma": s.draw_ma,
            "budget_ma": s.budget_ma,
            "link_unread": int(self._lib.lpsim_unread()) + len(self._pending),
        }

    def reset(self) -> None:
        """Power cycle: firmware and board from scratch, clock at 0, the flash (file) kept (not in the
        agreed API; extra)."""
        self._check()
        self._pending.clear()
        self._lib.lpsim_reset()

    def _release(self) -> None:
        with _loaded_lock:
            _loaded.discard(self._lib_file)

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._lib.lpsim_destroy()
        self._release()
        # The library stays mapped (ctypes cannot unload safely); a temporary copy's file goes.
        if self._tmpdir is not None:
            self._tmpdir.cleanup()

    def __enter__(self) -> SimPanel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
