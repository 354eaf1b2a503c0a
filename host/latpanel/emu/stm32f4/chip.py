"""The STM32F405 on the panel board: the machine with the core peripherals and the models the port
touches, wired as the board is (USART1 = the link, TIM3_CH3 on PB0 = OE, SPI1 on PA5/PA7 = the
chain, fed by DMA2 stream 3, USART1's receiver emptied by DMA2 stream 2, GPIOB/GPIOC = latch and address, OTG_FS = the
USB device on PA11/PA12, whose host side is latpanel.emu.usb), and the pin board that turns the drive pins into light.

RCC's reset flags: a power-on reset sets PORRSTF/PINRSTF/BORRSTF, SYSRESETREQ SFTRSTF, the IWDG
IWDGRSTF (RM0090 7.3.21); the machine calls back into here for the kind of reset it does.
"""
from __future__ import annotations

from ..board import PinBoard
from ..core_peripherals import CorePeripherals
from ..machine import Machine
from . import Dma2, FlashInterface, Gpio, Iwdg, OtgFs, Pwr, Rcc, Spi1, Tim2, Tim3, Usart1
from .sysmem import DEVICE_SIGNATURE_ADDRESS, device_signature

HSE_HZ = 8_000_000  # the board's crystal (clock.c: M = 8 from an 8 MHz HSE)


class Chip:
    def __init__(self, layout_path: str, *, crystal: bool = True) -> None:
        m = self.machine = Machine()
        m.attach_core(CorePeripherals(m))
        self.rcc = m.add(Rcc(m, hse_hz=HSE_HZ if crystal else None))
        m.clocks = self.rcc
        m.add(Pwr(m))
        self.flash_if = m.flash_if = m.add(FlashInterface(m))
        self.gpio = {port: m.add(Gpio(m, port)) for port in "ABC"}
        self._tx = bytearray()
        self.usart1 = m.add(Usart1(m, tx_sink=lambda byte, t_ps: self._tx.append(byte)))
        m.add(Tim2(m))
        m.add(Tim3(m, outputs={3: (self.gpio["B"], 0, 2)}))  # TIM3_CH3 on PB0, AF2 (drive.c)
        self.spi1 = m.add(Spi1(m))
        # stream 3 channel 3 feeds SPI1 (drive.c), stream 2 channel 4 empties USART1 (link.c)
        self.dma2 = m.add(Dma2(m, self.spi1, self.usart1))
        self.iwdg = m.add(Iwdg(m, self.rcc))
        self.otg_fs = m.add(OtgFs(m, gpio_a=self.gpio["A"]))  # USB on PA11/PA12 (usb_otg_fs.c)
        m.map_sysmem(DEVICE_SIGNATURE_ADDRESS, device_signature())
        self.pins = PinBoard(layout_path, m.trace, native=m.native)
        m.on_reset = self.rcc.note_reset  # SYSRESETREQ: SFTRSTF (the IWDG notes its own)

    # the link
    def link_in(self, data: bytes) -> None:
        self.usart1.offer(data)

    def link_out(self) -> bytes:
        self.usart1.drain()  # the frames the C model holds
        out, self._tx = bytes(self._tx), bytearray()
        return out

    def link_backlog(self) -> int:
        """Host bytes offered to USART1 that have not arrived yet (paced at its baud rate)."""
        return self.usart1.backlog()

    def usart_rx_lost(self) -> int:
        """Host bytes the USART lost: offered while its receiver was off (before the firmware
        set it up, during a reset)."""
        return self.usart1.rx_lost

    def pc(self) -> int:
        return self.machine.pc()
