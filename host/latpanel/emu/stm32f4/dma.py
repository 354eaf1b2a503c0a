"""DMA2 at 0x40026400 (RM0090 Rev 21 section 10): the streams that feed SPI1's transmit buffer and
the ones that empty USART1's receive buffer. The model is C (latpanel/emu/native_dma.c, where what
it moves, when, and what it refuses are described); this is its facade (latpanel.emu.native), which
also connects a running USART1_RX stream to the USART1 model (usart.py, Python): every byte the
USART receives with DMAR set is handed to the stream (`dma_rx`)."""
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
        self.usart = usart
        super().__init__(machine)
        if usart is not None:
            self.native.usart_connected(self._rx_attach)

    def _rx_attach(self, stream: int, attached: bool) -> None:
        """A USART1_RX stream started (attached) or stopped: the USART hands its bytes to it."""
        u = self.usart
        if not attached:
            u.dma_rx = None
            u.dma_rx_interrupts = lambda: False
            return
        lib, native = self.lib, self.native
        u.dma_rx = lambda byte, _t, stream=stream: bool(native.call(lib.lp_native_dma_rx, stream, byte))
        u.dma_rx_interrupts = lambda stream=stream: bool(lib.lp_dma_rx_interrupts(native.ptr, stream))
        u.dma_attached()
        self.machine.reschedule(u)
