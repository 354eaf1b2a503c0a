"""The Cortex-M4's System Control Space at 0xE000E000, which Unicorn does not model: SysTick, the
NVIC and the SCB registers the firmware uses. The model is C (latpanel/emu/native_scs.c, after the
ARMv7-M Architecture Reference Manual B3.2-B3.4 and RM0090 10.1, where its pending and priority
rules are described); exception entry and return are native_cpu.c's. This is its facade
(latpanel.emu.native)."""
from __future__ import annotations

from .native import SCS, NativePeripheral


class CorePeripherals(NativePeripheral):
    name = "SCS"
    base = 0xE000E000
    size = 0x1000
    model = SCS
