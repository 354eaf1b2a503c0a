"""DMA2 at 0x40026400 (RM0090 Rev 21 section 10): the streams that feed SPI1's transmit buffer and
the ones that empty USART1's receive buffer. The model is C (latpanel/emu/native_dma.c, where what
it moves, when, and what it refuses are described); this is its facade (latpanel.emu.native). The
USART1 model is C too (native_usart.c): a running USART1_RX stream takes its bytes in C, and such a
stream is recognised when the machine has a USART1 (its facade, stm32f4.Usart1, says so)."""
from __future__ import annotations

from ..native import DMA2, NativePeripheral


class Dma2(NativePeripheral):
    name = "DMA2"
    base = 0x4002_6400
    size = 0x400
    model = DMA2
    clock_gate = ("AHB1", 22)

    def __init__(self, machine, spi, usart=None) -> None:
        self.spi = spi  # stream 3/5 channel 3 feeds it (the C models are wired to each other)
        self.usart = usart  # stream 2/5 channel 4 empties it (likewise)
        super().__init__(machine)
