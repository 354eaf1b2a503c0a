"""The Cortex-M4's System Control Space at 0xE000E000, which Unicorn does not model: SysTick, the
NVIC and the SCB registers the firmware uses, after the ARMv7-M Architecture Reference Manual
(B3.2 SCB, B3.3 SysTick, B3.4 NVIC) and RM0090 10.1 (the STM32F4 implements 4 priority bits and
82 interrupt lines).

Pending state: an interrupt line is level-sensitive (a peripheral's request stays asserted while
its flag and enable are set); an IRQ is pending while it is latched (set by a rising level, ISPR or
STIR, cleared by ICPR or by being taken) or while its line is asserted and it is not active, so a
request still asserted when the handler returns is taken again (B3.4.1).
"""
from __future__ import annotations

from .bus import Peripheral, lane, merge_write

CPUID = 0x410FC241          # Cortex-M4 r0p1 (Cortex-M4 TRM 4.3.1)
PRIORITY_BITS = 4           # RM0090 10.1.1: 16 priority levels
IRQ_LINES = 82              # RM0090 table 61 (STM32F405/407)
FIXED = {1: -3, 2: -2, 3: -1}  # Reset, NMI, HardFault
SYSTICK, PENDSV = 15, 14


class CorePeripherals(Peripheral):
    name = "SCS"
    base = 0xE000E000
    size = 0x1000

    def reset(self) -> None:
        n = 16 + IRQ_LINES
        self.enabled = [False] * n
        self.latched = [False] * n
        self.level = [False] * n
        self.active = [False] * n
        self.priority = [0] * n     # as written, upper PRIORITY_BITS kept
        self._asserted: set[int] = set()      # lines whose level is high
        self._latched_irqs: set[int] = set()  # IRQs (>= 16) latched pending
        self.vtor = 0
        self.prigroup = 0
        self.ccr = 0x200            # STKALIGN (B3.2.8; Cortex-M4 reset value)
        self.scr = 0
        self.shcsr = 0
        self.cpacr = 0
        self.fpccr = 0xC0000000     # ASPEN | LSPEN (B3.2.20 / Cortex-M4 TRM)
        # SysTick: value at tick 0 of the current counting run, its start time, CSR bits
        self.st_csr = 0
        self.st_reload = 0
        self.st_start_value = 0
        self.st_start_ps = 0
        self.st_countflag = False
        self.st_seen_hits = 0

    # ---- priorities and pending (used by the machine)

    def group_priority_of(self, priority: int) -> int:
        mask = ~((2 << self.prigroup) - 1) & 0xFF
        return priority & mask

    def group_priority(self, number: int) -> int:
        if number in FIXED:
            return FIXED[number]
        return self.group_priority_of(self.priority[number])

    def is_pending(self, number: int) -> bool:
        return self.latched[number] or (self.level[number] and not self.active[number])

    def _can_take(self, number: int) -> bool:
        if number >= 16:
            return self.enabled[number]
        if number in (4, 5, 6):  # MemManage, BusFault, UsageFault: SHCSR enables
            return bool(self.shcsr & (1 << (12 + number)))
        return True

    def anything_pending(self) -> bool:
        """A cheap first test: some line is asserted or latched (or SysTick may have counted)."""
        self.advance(self.machine.now_ps)
        return bool(self._asserted or self._latched_irqs or any(self.latched[2:16]))

    def highest_pending(self) -> int | None:
        self.advance(self.machine.now_ps)
        best = None
        # only lines latched or asserted can be pending: a short scan instead of all 98
        for number in sorted({n for n in range(2, 16) if self.latched[n]} | self._asserted | self._latched_irqs):
            if self.is_pending(number) and self._can_take(number):
                if best is None or self.group_priority(number) < self.group_priority(best):
                    best = number
        return best

    def activate(self, number: int) -> None:
        self._latch(number, False)
        self.active[number] = True

    def deactivate(self, number: int) -> None:
        self.active[number] = False

    def nvic_level(self, number: int, level: bool) -> None:
        if level and not self.level[number]:
            self._latch(number, True)
        self.level[number] = level
        (self._asserted.add if level else self._asserted.discard)(number)

    def _latch(self, number: int, state: bool) -> None:
        self.latched[number] = state
        if number >= 16:
            (self._latched_irqs.add if state else self._latched_irqs.discard)(number)

    def pend(self, number: int) -> None:
        self._latch(number, True)
        self.machine.stop_soon()

    # ---- SysTick (B3.3): counts down at HCLK (CLKSOURCE = 1) or HCLK / 8

    def _tick_ps(self) -> int:
        hz = self.machine.clocks.hclk_hz() if self.machine.clocks is not None else 16_000_000
        if not self.st_csr & 4:
            hz //= 8
        return max(1, 10 ** 12 // hz)

    def _ticks(self, t_ps: int) -> int:
        return (t_ps - self.st_start_ps) // self._tick_ps()

    def _value_at(self, k: int) -> int:
        s, r = self.st_start_value, self.st_reload
        if k <= s:
            return s - k
        if r == 0:
            return 0
        return r - ((k - s - 1) % (r + 1))

    def _hits_until(self, k: int) -> int:
        """How many 1 -> 0 steps happened in ticks 1..k (each sets COUNTFLAG and pends SysTick)."""
        s, r = self.st_start_value, self.st_reload
        first = s if s >= 1 else (s + r + 1 if r else None)
        if first is None or k < first:
            return 0
        return 1 + ((k - first) // (r + 1) if r else 0)

    def _systick_running(self) -> bool:
        return bool(self.st_csr & 1)

    def _systick_restart(self, value: int) -> None:
        self.st_start_value = value
        self.st_start_ps = self.machine.now_ps
        self.st_seen_hits = 0

    def advance(self, now_ps: int) -> None:
        if not self._systick_running():
            return
        hits = self._hits_until(self._ticks(now_ps))
        if hits > self.st_seen_hits:
            self.st_seen_hits = hits
            self.st_countflag = True
            if self.st_csr & 2:
                self.latched[SYSTICK] = True

    def next_event(self) -> int | None:
        if not self._systick_running() or not self.st_csr & 2:
            return None
        s, r = self.st_start_value, self.st_reload
        first = s if s >= 1 else (s + r + 1 if r else None)
        if first is None:
            return None
        k = first + self.st_seen_hits * (r + 1) if r else (first if self.st_seen_hits == 0 else None)
        if k is None:
            return None
        return self.st_start_ps + k * self._tick_ps()

    # ---- registers

    def read(self, offset: int, size: int) -> int:
        return lane(self._read_word(offset & ~3), offset, size)

    def _read_word(self, off: int) -> int:
        if off == 0x010:
            v = self.st_csr | (self.st_countflag << 16)
            self.st_countflag = False  # COUNTFLAG clears on read (B3.3.3)
            return v
        if off == 0x014:
            return self.st_reload
        if off == 0x018:
            return self._value_at(self._ticks(self.machine.now_ps)) if self._systick_running() else self.st_start_value
        if off == 0x01C:
            return 0
        if 0x100 <= off < 0x120:
            return self._bits(self.enabled, (off - 0x100) * 8)
        if 0x180 <= off < 0x1A0:
            return self._bits(self.enabled, (off - 0x180) * 8)
        if 0x200 <= off < 0x220 or 0x280 <= off < 0x2A0:
            first = (off & 0x1F) * 8 + 16
            return sum(1 << i for i in range(32) if first + i < len(self.latched) and self.is_pending(first + i))
        if 0x300 <= off < 0x320:
            return self._bits(self.active, (off - 0x300) * 8)
        if 0x400 <= off < 0x4F0:
            first = 16 + (off - 0x400)
            return sum(self.priority[first + i] << (8 * i) for i in range(4) if first + i < len(self.priority))
        if off == 0xD00:
            return CPUID
        if off == 0xD04:
            active = next((n for n in range(len(self.active)) if self.active[n]), 0)
            pending = self.highest_pending() or 0
            return (active & 0x1FF) | ((pending & 0x1FF) << 12) | ((pending >= 16) << 22) | \
                (self.latched[PENDSV] << 28) | (self.latched[SYSTICK] << 26)
        if off == 0xD08:
            return self.vtor
        if off == 0xD0C:
            return 0xFA050000 | (self.prigroup << 8)
        if off == 0xD10:
            return self.scr
        if off == 0xD14:
            return self.ccr
        if 0xD18 <= off < 0xD24:
            first = 4 + (off - 0xD18)
            return sum(self.priority[first + i] << (8 * i) for i in range(4))
        if off == 0xD24:
            return self.shcsr
        if off == 0xD88:
            return self.cpacr
        if off == 0xF34:
            return self.fpccr
        return 0

    def _bits(self, flags: list, first_irq: int) -> int:
        first = 16 + first_irq
        return sum(1 << i for i in range(32) if first + i < len(flags) and flags[first + i])

    def write(self, offset: int, size: int, value: int) -> None:
        off = offset & ~3
        if 0x400 <= offset < 0x4F0 or 0xD18 <= offset < 0xD24:  # byte-addressable priorities
            first = (16 + offset - 0x400) if offset < 0x4F0 else (4 + offset - 0xD18)
            for i in range(size):
                if first + i < len(self.priority):
                    self.priority[first + i] = (value >> (8 * i)) & 0xFF & ~((1 << (8 - PRIORITY_BITS)) - 1)
            return
        word = merge_write(self._peek(off), offset, size, value)
        if off == 0x010:
            was = self._systick_running()
            self.st_csr = word & 0x7
            if self._systick_running() and not was:
                self._systick_restart(self.st_start_value)
        elif off == 0x014:
            self.st_reload = word & 0x00FFFFFF
        elif off == 0x018:  # any write clears the counter and COUNTFLAG (B3.3.4)
            self.st_countflag = False
            self._systick_restart(0)
        elif 0x100 <= off < 0x120 or 0x180 <= off < 0x1A0:
            first = 16 + ((off & 0x7F) if off < 0x180 else (off - 0x180)) * 8
            for i in range(32):
                if word >> i & 1 and first + i < len(self.enabled):
                    self.enabled[first + i] = off < 0x180
        elif 0x200 <= off < 0x220 or 0x280 <= off < 0x2A0:
            first = 16 + (off & 0x1F) * 8
            for i in range(32):
                if word >> i & 1 and first + i < len(self.latched):
                    self._latch(first + i, off < 0x280)
        elif off == 0xD04:
            for bit, number, state in ((26, SYSTICK, True), (25, SYSTICK, False), (28, PENDSV, True),
                                       (27, PENDSV, False)):
                if word >> bit & 1:
                    self.latched[number] = state
        elif off == 0xD08:
            self.vtor = word & 0xFFFFFF80
        elif off == 0xD0C:
            if word >> 16 == 0x05FA:  # VECTKEY (B3.2.6)
                self.prigroup = (word >> 8) & 7
                if word & (1 << 2):  # SYSRESETREQ
                    self.machine.system_reset("software")
        elif off == 0xD10:
            self.scr = word
        elif off == 0xD14:
            self.ccr = word
        elif off == 0xD24:
            self.shcsr = word
        elif off == 0xD88:
            self.cpacr = word
        elif off == 0xF34:
            self.fpccr = word
        elif off == 0xF00:  # STIR
            if (word & 0x1FF) < IRQ_LINES:
                self._latch(16 + (word & 0x1FF), True)

    def _peek(self, off: int) -> int:
        if off == 0x010:
            return self.st_csr
        if off in (0x014, 0xD08, 0xD10, 0xD14, 0xD24, 0xD88, 0xF34):
            return self._read_word(off)
        return 0
