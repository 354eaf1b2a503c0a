"""SPI1 at 0x40013000, IRQ 35, on APB2 (RM0090 Rev 21 section 28), master mode: the model is C
(latpanel/emu/native_spi.c, where its timing, the DMA's bursts and the pin trace are described);
this is its facade (latpanel.emu.native)."""
from __future__ import annotations

from ..native import SPI1, NativePeripheral, time_or_none


class Spi1(NativePeripheral):
    name = "SPI1"
    base = 0x4001_3000
    size = 0x400
    model = SPI1
    clock_gate = ("APB2", 12)
    irq_number = 35

    def frame_end(self) -> int | None:
        """When the frame being shifted ends (TXE refills, BSY clears), or None."""
        return time_or_none(self.native.call(self.lib.lp_spi_frame_end))
