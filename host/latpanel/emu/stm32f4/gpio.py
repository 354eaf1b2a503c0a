"""GPIO ports A, B, C at 0x40020000 + 0x400 * n (RM0090 Rev 21 section 8, registers 8.4).

Registers: MODER, OTYPER, OSPEEDR, PUPDR (reset values per port, 8.4.1-8.4.4: A 0xA8000000 /
0x0C000000 / 0x64000000, B 0x00000280 / 0x000000C0 / 0x00000100, the others 0), IDR, ODR, BSRR
(write-only, reads 0; "If both BSx and BRx are set, BSx has priority", 8.4.7), LCKR (the
write 1 / write 0 / write 1 key sequence of 8.4.8 freezes the selected pins' configuration until
reset) and AFRL/AFRH.

A pin's level is what drives it: ODR in output mode (MODER = 01), the connected peripheral's
output in alternate-function mode (MODER = 10, `connect_af`), nothing otherwise. Every change of
a driven level goes to machine.trace.pin(port, pin, level, t), also when a pin starts being driven
at another level than it last showed (a mode change); the trace has no "floating", so a pin that
stops being driven keeps its last traced level. A peripheral in alternate function calls
`refresh(pin, t)` after its output may have changed, with the exact time. IDR reads the driven
level, else the level applied from outside (`drive`), else the pull (pull-up 1, pull-down and
floating 0); analog pins read 0 (8.3.12).
Open-drain outputs are traced at their ODR level (the board's drive pins are push-pull)."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

RESET = {"A": (0xA800_0000, 0x0C00_0000, 0x6400_0000), "B": (0x0000_0280, 0x0000_00C0, 0x0000_0100)}
MODE_INPUT, MODE_OUTPUT, MODE_AF, MODE_ANALOG = 0, 1, 2, 3
LCKK = 1 << 16


def _field_mask(pins: int, width: int) -> int:
    """The register bits of the given pins for fields of `width` bits."""
    return sum(((1 << width) - 1) << (width * p) for p in range(16) if pins >> p & 1)


class Gpio(Peripheral):
    size = 0x400

    def __init__(self, machine, port: str) -> None:
        self.port = port
        self.name = "GPIO" + port
        self.base = 0x4002_0000 + 0x400 * (ord(port) - ord("A"))
        self.clock_gate = ("AHB1", ord(port) - ord("A"))
        self._drivers: dict = {}   # pin -> (af, level function of the peripheral)
        self._external: dict = {}  # pin -> level applied from outside the chip
        super().__init__(machine)

    def reset(self) -> None:
        self.moder, self.ospeedr, self.pupdr = RESET.get(self.port, (0, 0, 0))
        self.otyper = self.odr = 0
        self.afr = [0, 0]
        self._locked = 0         # pins whose configuration LCKR froze
        self._lock_active = False
        self._lckr = 0
        self._lock_step = 0
        self._level: list = [None] * 16  # the level last traced per pin (kept while undriven)
        self._outputs_of, self._outputs = None, 0
        self._refresh_all(self.machine.now_ps)

    # ---- what other models and the board use ----

    def mode(self, pin: int) -> int:
        return (self.moder >> (2 * pin)) & 3

    def alternate(self, pin: int) -> int | None:
        """The pin's alternate function number when it is in AF mode, else None."""
        return (self.afr[pin >> 3] >> (4 * (pin & 7))) & 0xF if self.mode(pin) == MODE_AF else None

    def connect_af(self, pin: int, af: int, level) -> None:
        """A peripheral drives `pin` in alternate function `af`; level() is its output (0/1) or
        None while it drives nothing."""
        self._drivers[pin] = (af, level)

    def drive(self, pin: int, level: int | None) -> None:
        """The board applies a level to an input pin (None: released)."""
        self._external[pin] = level

    def refresh(self, pin: int, t_ps: int) -> None:
        level = self._driven(pin)
        if level is not None and level != self._level[pin]:
            self.machine.trace.pin(self.port, pin, level, t_ps)
            self._level[pin] = level

    def _driven(self, pin: int) -> int | None:
        mode = self.mode(pin)
        if mode == MODE_OUTPUT:
            return (self.odr >> pin) & 1
        if mode == MODE_AF and pin in self._drivers and self._drivers[pin][0] == self.alternate(pin):
            return self._drivers[pin][1]()
        return None

    def _refresh_all(self, t_ps: int) -> None:
        for pin in range(16):
            self.refresh(pin, t_ps)

    def _output_pins(self) -> int:
        """The pins in output mode, as a mask (kept until MODER changes)."""
        if self._outputs_of != self.moder:
            self._outputs_of = self.moder
            self._outputs = sum(1 << pin for pin in range(16) if self.mode(pin) == MODE_OUTPUT)
        return self._outputs

    def _idr(self) -> int:
        outputs = self._output_pins()  # they read back their ODR bit; only the others are walked
        idr = self.odr & outputs
        for pin in range(16):
            if outputs >> pin & 1:
                continue
            level = self._driven(pin)
            if level is None and self.mode(pin) != MODE_ANALOG:
                level = self._external.get(pin)
                if level is None:
                    level = 1 if (self.pupdr >> (2 * pin)) & 3 == 1 else 0
            idr |= (level or 0) << pin
        return idr

    # ---- registers ----

    def _word(self, reg: int) -> int:
        if reg == 0x1C:
            return self._lckr | (LCKK if self._lock_active else 0)
        if reg == 0x10:
            return self._idr()  # computed only when read: it walks every pin
        return {0x00: self.moder, 0x04: self.otyper, 0x08: self.ospeedr, 0x0C: self.pupdr,
                0x14: self.odr, 0x20: self.afr[0], 0x24: self.afr[1]}.get(reg, 0)

    def read(self, offset: int, size: int) -> int:
        return lane(self._word(offset & ~3), offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        reg = offset & ~3
        if reg in (0x14, 0x18):
            if reg == 0x18:  # BSRR: unwritten lanes are 0, i.e. no action
                word = merge_write(0, offset, size, value)
                odr = (self.odr & ~(word >> 16) | word) & 0xFFFF  # set after reset: BSx wins
            else:
                odr = merge_write(self.odr, offset, size, value) & 0xFFFF
            changed, self.odr = odr ^ self.odr, odr
            now = self.machine.now_ps
            for pin in range(16):  # ODR sets only output pins' levels: the others stay as they are
                if changed >> pin & 1:
                    self.refresh(pin, now)
            return
        if reg == 0x1C:
            self._lock_key(merge_write(self._word(reg), offset, size, value))
        else:
            word = merge_write(self._word(reg), offset, size, value)
            if reg in (0x00, 0x08, 0x0C):
                keep = _field_mask(self._locked, 2)
                name = {0x00: "moder", 0x08: "ospeedr", 0x0C: "pupdr"}[reg]
                setattr(self, name, (getattr(self, name) & keep) | (word & ~keep))
            elif reg == 0x04:
                self.otyper = (self.otyper & self._locked) | (word & ~self._locked & 0xFFFF)
            elif reg in (0x20, 0x24):
                half = (reg - 0x20) // 4
                keep = _field_mask((self._locked >> (8 * half)) & 0xFF, 4)
                self.afr[half] = (self.afr[half] & keep) | (word & ~keep)
        self._refresh_all(self.machine.now_ps)

    def _lock_key(self, word: int) -> None:
        """8.4.8: WR LCKR[16] = 1 + LCKR[15:0]; WR 0 + same; WR 1 + same; then locked until reset."""
        if self._lock_active:
            return
        pins, key = word & 0xFFFF, bool(word & LCKK)
        expected_key = (True, False, True)[self._lock_step]
        if key == expected_key and (self._lock_step == 0 or pins == self._lckr):
            self._lckr = pins
            self._lock_step += 1
            if self._lock_step == 3:
                self._locked = pins
                self._lock_active = True
                self._lock_step = 0
        else:
            self._lock_step = 0
            self._lckr = pins
