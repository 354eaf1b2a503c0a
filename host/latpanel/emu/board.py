"""The panel as the emulated STM32F4 board's pins drive it: the pin trace (latpanel.emu.trace)
decoded by the electronics a board with shift-register LED drivers has, as the layout file wires
them (latpanel.sim.board, computed from the layout JSON, never from the firmware's tables).

    chain     each bit of a transfer enters the shift register at its rising SCK edge, at chain
              index 0 (the driver nearest the data input), pushing the others one step towards the
              far end: after an n-bit transfer, the bit that left MOSI j-th sits at index n - 1 - j
              (lp_port.h). Bits pushed past the chain's end are lost (drive.c's pad zeros).
    LAT       its rising edge copies the shift register into the drivers' latches; a latch takes
              the bits whose SCK edge came at or before it.
    address   PC0..PC7 read as a number (PC0 = bit 0): scan line bits, then module select bits;
              the layout's row_of_address turns it into a row. Pins that change at the same
              instant (one BSRR write) are one address change: the levels in between never exist.
    OE        while low, the latched bits of the addressed row are lit; lit time is integrated per
              row and chain index in integer picoseconds.

Refresh and light, as simulator/virtual_board.h defines them: a refresh is the interval between two
switches to row 0's address, complete when every row was addressed and had display time in it; at
its end the perceived value of an LED channel is its lit time over its row's full scale, in [0, 1].
The full scale of virtual_board.c is the sum of the row's slot periods without the settling slot
(the dark blank after an address change). A slot's period is a timer reload, which no pin shows;
what the pins show is its start (OE's falling edge) and that the next slot or the next row follows.
So here a row's display time runs from its first OE assertion after the address change (the blank
before it excluded, as virtual_board.c excludes the settling slot) to the next address change, and
the full scale is the refresh's display time shared equally by its rows: what the eye integrates is
light per time, so a row whose visit an interrupt stretched is not dimmer than the others, while
the refresh as a whole is (every row's share of the time is smaller). With slots back to back and
equal rows this is the sum of a row's slot periods, virtual_board.c's number; a gap between slots
(interrupt latency, a latch waiting for the shift) counts as the dark time it is. A row addressed
but never lit has its whole visit as display time (it is dark, and the refresh is complete). Counters: pulses are OE assertions (a dark slot leaves no mark on the pin), violations
are a latch or an address change while OE is low and an address no row answers to.

Power-on levels: all pins low except OE, inactive (drive.c sets it high before it drives it). So
the firmware's first set_address(0) changes no pin: the first refresh starts at the second visit
to row 0. Rows: a one-row board never switches address, so its refreshes cannot be seen on pins.
Events must come in time order; one that comes late (a producer behind another) is taken at the
latest time seen and counted as `late_events`. Events at the same instant take effect in the order
they come; an address change is judged (lit or not) with OE as it is after all of that instant.
"""
from __future__ import annotations

import ctypes
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..sim.board import BoardDescription, board_from_layout
from ..sim.engine import inverse_cie
from .trace import Trace


@dataclass(frozen=True)
class Wiring:
    """Which pin carries which panel signal, and the level at which it acts."""

    sck: tuple[str, int]
    mosi: tuple[str, int]
    lat: tuple[str, int]
    lat_active: int  # the edge into this level latches
    oe: tuple[str, int]
    oe_active: int   # the level at which the latched row is lit
    address: tuple[tuple[str, int], ...]  # address bit 0 first


# firmware/ports/stm32f4/drive.c: PA5 SPI1_SCK = CLK, PA7 SPI1_MOSI = DATA (SPI mode 0, data
# sampled on the rising edge, LSB first); PB1 LAT, GPIO, active-high pulse; PB0 OE, TIM3_CH3,
# active low; PC0..PC7 address lines, then module select bits (ADDRESS_MASK 0xFF).
WIRING = Wiring(sck=("A", 5), mosi=("A", 7), lat=("B", 1), lat_active=1, oe=("B", 0), oe_active=0,
                address=tuple(("C", k) for k in range(8)))


BOARD_COUNTS = ("refreshes", "incomplete_refreshes", "pulses", "latches", "lit_ps", "latch_while_lit",
                "address_while_lit", "unknown_address", "late_events", "last_refresh_ps", "now_ps")
PENDING_BITS = 1 << 20  # two of the longest DMA burst (65535 bytes)
ROLE_SCK, ROLE_MOSI, ROLE_LAT, ROLE_OE, ROLE_ADDRESS = 1, 2, 3, 4, 5
REFRESH_FN = ctypes.CFUNCTYPE(None, ctypes.c_uint64)


class PinBoard:
    """The panel behind `trace`'s pins, wired as the layout file (or description) says. The
    electronics are C (native_board.c); with `native` (the machine's C models) the board takes the
    models' pin trace there directly, otherwise it subscribes to `trace` (a test's own trace)."""

    def __init__(self, layout: str | os.PathLike | BoardDescription, trace: Trace,
                 wiring: Wiring = WIRING, native=None) -> None:
        from .native import library

        self.board = layout if isinstance(layout, BoardDescription) else board_from_layout(str(layout))
        b = self.board
        self.wiring = wiring
        self.lib = lib = library()
        target = b.target.reshape(b.rows, b.row_bits)
        self._wired = target >= 0
        self._wired_target = target[self._wired]
        self._refresh_callbacks: list[Callable[[int, int], None]] = []
        # the arrays the C board works in (owned here)
        self._row_of_address = np.ascontiguousarray(b.row_of_address, dtype=np.int32)
        self._shift = np.zeros(b.row_bits, dtype=np.uint8)
        self._latched = np.zeros(b.row_bits, dtype=np.uint8)
        self._lit = np.zeros((b.rows, b.row_bits), dtype=np.int64)
        self._full = np.zeros(b.rows, dtype=np.int64)
        self._seen = np.zeros(b.rows, dtype=np.uint8)
        self._pending_bits = np.zeros(PENDING_BITS, dtype=np.uint8)
        self._perceived = np.zeros((b.cells, b.channels), dtype=np.float64)
        self._c = (ctypes.c_ubyte * lib.lp_board_bytes())()
        self.ptr = ctypes.addressof(self._c)
        self._on_end = REFRESH_FN(self._end_refresh)  # kept: C calls it
        address = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        lib.lp_board_init(self.ptr, b.rows, b.row_bits, len(self._row_of_address), address(self._row_of_address),
                          address(self._shift), address(self._latched), address(self._lit), address(self._full),
                          address(self._seen), address(self._pending_bits), PENDING_BITS, wiring.lat_active,
                          wiring.oe_active, ctypes.cast(self._on_end, ctypes.c_void_p))
        ports = "ABC"
        for (port, pin), role in ((wiring.sck, ROLE_SCK), (wiring.mosi, ROLE_MOSI), (wiring.lat, ROLE_LAT),
                                  (wiring.oe, ROLE_OE)):
            lib.lp_board_role(self.ptr, ports.index(port), pin, role)
        for k, (port, pin) in enumerate(wiring.address):
            lib.lp_board_role(self.ptr, ports.index(port), pin, ROLE_ADDRESS + k)
        self._counts = (ctypes.c_uint64 * len(BOARD_COUNTS))()
        self._error: BaseException | None = None
        if native is not None:
            native.attach_board(self)
        else:
            trace.on_pin(self._on_pin)
            trace.on_shift(self._on_shift)

    # --- reading
    def perceived(self) -> np.ndarray:
        """(cells, channels) float64 in [0, 1]: the last complete refresh's light (zero before one)."""
        return self._perceived.copy()

    def perceived_uint8(self) -> np.ndarray:
        """The perceived light through the inverse of the default CIE table (latpanel.sim.engine)."""
        return inverse_cie(self._perceived)

    @property
    def latched(self) -> np.ndarray:
        """The drivers' latched bits, by chain index (0 nearest the data input)."""
        return self._latched.copy()

    def stats(self) -> dict:
        self.lib.lp_board_counts(self.ptr, self._counts)
        c = dict(zip(BOARD_COUNTS, (int(v) for v in self._counts)))
        last = c.pop("last_refresh_ps")
        now = c.pop("now_ps")
        violations = c["latch_while_lit"] + c["address_while_lit"] + c["unknown_address"]
        return {**c, "violations": violations, "last_refresh_ps": last,
                "refresh_hz": 1e12 / last if last else 0.0, "now_ps": now}

    def on_refresh(self, callback: Callable[[int, int], None]) -> None:
        """callback(refresh_index from 1, end time in ps) after each complete refresh; perceived()
        is that refresh's light inside it."""
        self._refresh_callbacks.append(callback)

    def settle(self, t_ps: int) -> None:
        """Everything before t_ps has been reported: take pending pin changes and integrate the
        light up to t_ps."""
        self.lib.lp_board_settle(self.ptr, int(t_ps))
        self._raise()

    # --- trace events (a test's own trace)
    def _on_pin(self, port: str, pin: int, level: int, t_ps: int) -> None:
        self.lib.lp_board_pin(self.ptr, "ABC".index(port), pin, 1 if level else 0, int(t_ps))
        self._raise()

    def _on_shift(self, bits: bytes, t0_ps: int, ps_per_bit: int) -> None:
        data = bytes(bits)
        self.lib.lp_board_shift(self.ptr, data, len(data), int(t0_ps), max(1, int(ps_per_bit)))
        self._raise()

    def feed(self, native) -> None:
        """The C models' buffered trace (native.py's drain)."""
        self.lib.lp_board_feed(self.ptr, native.ptr)
        self._raise()

    # --- a complete refresh (called from C, before the next refresh clears lit and full)
    def _end_refresh(self, t: int) -> None:
        try:
            share = self._lit / (self._full.sum() / len(self._full))
            values = np.zeros(self.board.cells * self.board.channels, dtype=np.float64)
            np.add.at(values, self._wired_target, share[self._wired])
            np.minimum(values, 1.0, out=values)  # a channel on two chain positions adds up: bounded
            self._perceived = values.reshape(self.board.cells, self.board.channels)
            self.lib.lp_board_counts(self.ptr, self._counts)
            index = int(self._counts[0])
            for cb in list(self._refresh_callbacks):
                cb(index, int(t))
        except BaseException as exc:  # noqa: BLE001 (cannot cross C: raised after the call)
            if self._error is None:
                self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
