"""IWDG, the independent watchdog, at 0x40003000 (RM0090 Rev 21 section 19): the model is C
(latpanel/emu/native_iwdg.c, where its keys, prescaler and timeout are described); this is its
facade (latpanel.emu.native). At the timeout the RCC's IWDGRSTF is set (`rcc.note_reset("iwdg")`)
and the machine resets the system."""
from __future__ import annotations

from ..native import IWDG, NativePeripheral


class Iwdg(NativePeripheral):
    name = "IWDG"
    base = 0x4000_3000
    size = 0x400
    model = IWDG

    def __init__(self, machine, rcc=None) -> None:
        self._rcc = rcc  # None: the machine's clocks, which the RCC model is
        super().__init__(machine)
        self.native.on_watchdog = self._fired

    def _fired(self) -> None:
        rcc = self._rcc if self._rcc is not None else self.machine.clocks
        if hasattr(rcc, "note_reset"):
            rcc.note_reset("iwdg")
        self.machine.system_reset()
