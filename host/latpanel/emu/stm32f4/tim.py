"""TIM2 (0x40000000, IRQ 28, 32-bit counter) and TIM3 (0x40000400, IRQ 29, 16-bit), the
general-purpose timers of RM0090 Rev 21 section 18: the model is C (latpanel/emu/native_tim.c,
where what it counts and how is described); these are its facades (latpanel.emu.native)."""
from __future__ import annotations

from ..native import TIM2, NativePeripheral


class GeneralPurposeTimer(NativePeripheral):
    size = 0x400
    which = 0  # 0: TIM2, 1: TIM3

    def __init__(self, machine, outputs: dict | None = None) -> None:
        self.model = TIM2 + self.which
        super().__init__(machine)
        for channel, (gpio, pin, af) in (outputs or {}).items():  # channel 1..4 -> (gpio facade, pin, af)
            gpio.connect_timer(pin, af, self, channel)

    def channel_level(self, channel: int) -> int | None:
        """The OCx output (channel 1..4): OCxREF xor CCxP while CCxE, else None (not driven)."""
        level = self.native.call(self.lib.lp_tim_channel_level, self.which, channel)
        return None if level < 0 else level


class Tim2(GeneralPurposeTimer):
    name = "TIM2"
    base = 0x4000_0000
    which = 0
    bits = 32
    irq_number = 28
    clock_gate = ("APB1", 0)


class Tim3(GeneralPurposeTimer):
    """TIM3; the board passes outputs={3: (gpio_b, 0, 2)} for TIM3_CH3 on PB0 (AF2)."""
    name = "TIM3"
    base = 0x4000_0400
    which = 1
    bits = 16
    irq_number = 29
    clock_gate = ("APB1", 1)
