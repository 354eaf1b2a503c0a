"""Peripheral models of the STM32F405/407, each a `Peripheral` (latpanel.emu.bus) written from
RM0090 (the reference manual) and DS8626 (the datasheet's timings), one module each. GPIO, TIM2/3,
SPI1 and DMA2, which the scan touches every few microseconds, USART1, which receives a byte every
5 us while streaming, the IWDG and OTG_FS are C (latpanel/emu/native_*.c, whose header comments give their
semantics): their modules here are the facades (latpanel.emu.native).

    rcc       Rcc             0x40023800  clock tree, oscillator start-up, reset flags; the machine's Clocks
    pwr       Pwr             0x40007000  voltage scaling (VOS / VOSRDY)
    flash_if  FlashInterface  0x40023C00  key unlock, sector/mass erase, byte..word programming, BSY, errors
    gpio      Gpio(port)      0x40020000 + 0x400 * n   ports A, B, C ...; the pin trace of driven pins
    usart     Usart1          0x40011000  IRQ 37, the link (tx_sink, offer), paced at the baud rate
    tim       Tim2, Tim3      0x40000000, 0x40000400  IRQ 28, 29; one-pulse, PWM on a pin (TIM3_CH3 = PB0)
    spi       Spi1            0x40013000  IRQ 35, master transmit; trace.shift per frame or DMA burst
    dma       Dma2            0x40026400  IRQ 56..60, 68..70; memory to SPI1_TX, USART1_RX to memory
    iwdg      Iwdg            0x40003000  LSI watchdog; system reset and IWDGRSTF at timeout
    otg_fs    OtgFs           0x50000000  IRQ 67, USB device mode; the bus's host side (latpanel.emu.usb)
    sysmem    device_signature()  the bytes at 0x1FFF7A10.. (96-bit UID, F_SIZE), read-only

A model with a `clock_gate = (bus, bit)` attribute is clocked by that RCC enable bit (RCC_AHB1ENR,
RCC_APB1ENR, RCC_APB2ENR): gating accesses on it is the machine's job. Time is machine.now_ps
(emulated picoseconds); no model looks at the host clock."""
from .dma import Dma2
from .flash_if import FlashInterface
from .gpio import Gpio
from .iwdg import Iwdg
from .otg_fs import OtgFs
from .pwr import Pwr
from .rcc import Rcc
from .spi import Spi1
from .sysmem import DEVICE_SIGNATURE_ADDRESS, device_signature
from .tim import Tim2, Tim3
from .usart import Usart1

__all__ = ["Dma2", "Rcc", "Pwr", "FlashInterface", "Gpio", "Usart1", "Tim2", "Tim3", "Spi1", "Iwdg", "OtgFs",
           "DEVICE_SIGNATURE_ADDRESS", "device_signature"]
