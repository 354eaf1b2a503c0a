"""What a peripheral model is, and what it may ask of the machine.

A model owns one register block (base, size). The machine calls `read`/`write` for every access
by the CPU (offset from base, size 1, 2 or 4 bytes; registers are 32-bit words, and a byte or
half-word access reads or writes the addressed lanes of the word, RM0090 2.2: "byte (8-bit),
half-word (16-bit) and word (32-bit) accesses"), always after `advance(now)` has brought the
model's state up to the access's time. A model that changes by itself at a later time says when,
in two ways:

    next_event()   a change the CPU must not run past: an interrupt line may rise, a reset, a
                   clock switch. The machine ends its run there and calls advance(t).
    next_change()  any change at all, also one only a pin or the pin trace shows (a timer's
                   compare on OE, the end of a DMA burst's bits), at or before next_event();
                   default next_event(). The machine calls advance(t) for it, in time order
                   across the models, before the CPU's next bus access after t and at the end of
                   the run, without stopping the CPU: what the CPU can see of such a change is a
                   register, which the model computes for the access's time anyway.

Models never look at the host's clock.

Interrupt lines are level signals (RM0090 10.1: the peripherals' requests stay asserted while
their flag and enable are set): a model sets its line with `irq.set(level)` whenever the level
may have changed, and the NVIC model pends the interrupt on a rising level and again after the
handler returns while the level is still high.
"""
from __future__ import annotations

from typing import Protocol


class Irq:
    """One interrupt line into the NVIC; `number` is the position in RM0090 table 61 (IRQ n,
    exception number 16 + n)."""

    def __init__(self, number: int, sink=None) -> None:
        self.number = number
        self.level = False
        self._sink = sink  # the NVIC: sink(number, level)

    def set(self, level: bool) -> None:
        level = bool(level)
        if level != self.level:
            self.level = level
            if self._sink is not None:
                self._sink(self.number, level)


class Clocks(Protocol):
    """The clock tree as the RCC model has it configured (RM0090 6.2), in Hz."""

    def sysclk_hz(self) -> int: ...
    def hclk_hz(self) -> int: ...
    def pclk1_hz(self) -> int: ...
    def pclk2_hz(self) -> int: ...
    def apb1_timer_hz(self) -> int: ...   # TIM2..7, 12..14: PCLK1, x2 when the APB1 prescaler is not 1
    def apb2_timer_hz(self) -> int: ...   # TIM1, 8..11
    def enabled(self, bus: str, bit: int) -> bool: ...  # RCC_<bus>ENR bit set (bus: AHB1, APB1, APB2)


class MachineView(Protocol):
    """What a peripheral model may use of the machine."""

    now_ps: int                       # emulated time of the access or event being handled
    clocks: Clocks

    def irq(self, number: int) -> Irq: ...
    def reschedule(self) -> None: ...            # the caller's next_event() changed
    def flash_bytes(self) -> bytearray: ...      # the 1 MB flash array (FLASH interface model)
    def read_memory(self, address: int, size: int) -> bytes: ...  # as a DMA stream reads it
    def write_memory(self, address: int, data: bytes) -> None: ...  # as a DMA stream writes it
    def flash_changed(self, offset: int, size: int) -> None: ...  # after the model wrote into it
    def system_reset(self) -> None: ...          # SYSRESETREQ, IWDG: reset at the end of this step
    @property
    def trace(self): ...                         # latpanel.emu.trace.Trace


class Peripheral:
    """A register block. Subclasses set `name`, `base`, `size` and implement `read`/`write`; models
    that change by themselves implement `advance` and `next_event`."""

    name = "peripheral"
    base = 0
    size = 0x400

    def __init__(self, machine: MachineView) -> None:
        self.machine = machine
        self.reset()

    def reset(self) -> None:
        """The block's reset state (RM0090's reset value of every register)."""

    def read(self, offset: int, size: int) -> int:
        return 0

    def write(self, offset: int, size: int, value: int) -> None:
        pass

    def advance(self, now_ps: int) -> None:
        """Bring the model's state up to now_ps (never called with a time earlier than before)."""

    def next_event(self) -> int | None:
        """The emulated time (ps) of the next change the CPU must see at once (an interrupt line,
        a reset, a clock), or None."""
        return None

    def next_change(self) -> int | None:
        """The emulated time (ps) of the next change the model makes by itself, seen or not by
        the CPU at once (at or before next_event()), or None."""
        return self.next_event()


def merge_write(old: int, offset: int, size: int, value: int) -> int:
    """The 32-bit word at (offset & ~3) after a `size`-byte write of `value` at `offset`."""
    shift = (offset & 3) * 8
    mask = ((1 << (8 * size)) - 1) << shift
    return (old & ~mask) | ((value << shift) & mask)


def lane(word: int, offset: int, size: int) -> int:
    """The `size` bytes at `offset` of a 32-bit register word (a byte or half-word read)."""
    return (word >> ((offset & 3) * 8)) & ((1 << (8 * size)) - 1)
