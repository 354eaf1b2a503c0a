"""GPIO ports A, B, C at 0x40020000 + 0x400 * n (RM0090 Rev 21 section 8): the model is C
(latpanel/emu/native_gpio.c, where its registers and pin semantics are described); this is its
facade (latpanel.emu.native)."""
from __future__ import annotations

from ..native import GPIOA, NativePeripheral

MODE_AF = 2


class Gpio(NativePeripheral):
    size = 0x400

    def __init__(self, machine, port: str) -> None:
        self.port = port
        self.index = ord(port) - ord("A")
        self.model = GPIOA + self.index
        self.name = "GPIO" + port
        self.base = 0x4002_0000 + 0x400 * self.index
        self.clock_gate = ("AHB1", self.index)
        super().__init__(machine)

    def mode(self, pin: int) -> int:
        return (self.read(0x00, 4) >> (2 * pin)) & 3

    def alternate(self, pin: int) -> int | None:
        """The pin's alternate function number when it is in AF mode, else None."""
        if self.mode(pin) != MODE_AF:
            return None
        return (self.read(0x20 + 4 * (pin >> 3), 4) >> (4 * (pin & 7))) & 0xF

    def connect_timer(self, pin: int, af: int, timer, channel: int) -> None:
        """The timer's channel (1..4) drives `pin` in alternate function `af`."""
        self.native.call(self.lib.lp_gpio_connect_timer, self.index, pin, af, timer.which, channel)

    def drive(self, pin: int, level: int | None) -> None:
        """The board applies a level to an input pin (None: released)."""
        self.native.call(self.lib.lp_gpio_drive, self.index, pin, -1 if level is None else int(bool(level)))
