"""TIM2 (0x40000000, IRQ 28, 32-bit counter) and TIM3 (0x40000400, IRQ 29, 16-bit), the
general-purpose timers of RM0090 Rev 21 section 18 (registers 18.4), in edge-aligned upcounting.

The counter clock CK_CNT is the APB1 timer clock (machine.clocks.apb1_timer_hz(): PCLK1, x2 when
the APB1 prescaler is not 1, 7.2) divided by PSC + 1; CK_PSC edges lie on a fixed grid from the
moment the model first saw that clock, so CNT is computed exactly from emulated time. The counter
counts 0..ARR and overflows to 0 with an update event (18.3.2): UIF (unless UDIS), the preload
registers are loaded (PSC always, ARR when ARPE, CCRx when OCxPE), and in one-pulse mode CEN
clears ("counter stops counting at the next update event", 18.4.1). EGR.UG re-initialises the
counter and the prescaler counter and loads the preloads; with URS = 1 it sets no UIF (18.4.1).
UIF.UIE (and CCxIF.CCxIE, TIF.TIE) drive the interrupt line (18.4.4). SR bits clear by writing 0.

Output compare (18.3.9-18.3.10, 18.4.7): OCxREF in PWM mode 1 is active while CNT < CCRx, in PWM
mode 2 while CNT >= CCRx (always compared, also while the counter is stopped); 100/101 force it,
001/010/011 set/clear/toggle it on a match, 000 freezes it. The channel output is OCxREF xor CCxP
when CCxE, else not driven. A channel wired to a pin (`outputs={channel: (gpio, pin, af)}`, e.g.
TIM3_CH3 on PB0 in AF2) is connected to that GPIO model, which traces the pin while it is in that
alternate function; every change is reported at its exact time.

Not modelled: down/center-aligned counting, input capture, slave modes and triggers (SMCR),
DMA bursts (DCR/DMAR stored), the clock-division CKD, OCxFE/OCxCE."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

PS_PER_S = 10 ** 12
CR1_CEN, CR1_UDIS, CR1_URS, CR1_OPM, CR1_ARPE = 1, 2, 4, 8, 0x80
SR_UIF, SR_TIF = 1, 0x40
EGR_UG, EGR_TG = 1, 0x40
SR_RC_W0 = 0x1E5F
CCR_OFFSETS = (0x34, 0x38, 0x3C, 0x40)


class GeneralPurposeTimer(Peripheral):
    size = 0x400
    bits = 16
    irq_number = 0

    def __init__(self, machine, outputs: dict | None = None) -> None:
        self._irq = machine.irq(self.irq_number)
        self._outputs = dict(outputs or {})  # channel 1..4 -> (gpio model, pin, af)
        super().__init__(machine)
        for channel, (gpio, pin, af) in self._outputs.items():
            gpio.connect_af(pin, af, lambda channel=channel: self.channel_level(channel))

    def reset(self) -> None:
        self._mask = (1 << self.bits) - 1
        self.cr1 = self.cr2 = self.smcr = self.dier = self.sr = 0
        self.ccmr = [0, 0]
        self.ccer = 0
        self.psc = self._psc = 0                  # preload, active
        self.arr = self._arr = self._mask         # 18.4.12: reset 0xFFFF FFFF (16 bits on TIM3)
        self.ccr = [0] * 4
        self._ccr = [0] * 4
        self._ref = [0] * 4                       # OCxREF kept by modes 000..011
        self.dcr = self.dmar = self.or_ = 0
        self._cnt = self._phase = self._tick = 0  # CNT, the prescaler counter, at CK_PSC edge _tick
        self._hz = None
        self._epoch = 0
        self._irq.set(False)
        self._changed(self.machine.now_ps)

    # ---- the clock grid ----

    def _tick_at(self, t: int) -> int:
        return (t - self._epoch) * self._hz // PS_PER_S

    def _time_of(self, k: int) -> int:
        return self._epoch + -(-k * PS_PER_S // self._hz)

    def _clock(self, now: int) -> None:
        hz = self.machine.clocks.apb1_timer_hz()
        if hz != self._hz:  # first use, or the clock tree changed: a new grid from now
            self._hz, self._epoch, self._tick = hz, now, 0

    # ---- counting ----

    def _is_output(self, i: int) -> bool:
        return (self.ccmr[i >> 1] >> (8 * (i & 1))) & 3 == 0

    def _ocm(self, i: int) -> int:
        return (self.ccmr[i >> 1] >> (8 * (i & 1) + 4)) & 7

    def _preloaded(self, i: int) -> bool:
        return bool((self.ccmr[i >> 1] >> (8 * (i & 1) + 3)) & 1)

    def _to_overflow(self) -> int:
        """CK_CNT increments to the next overflow (CNT past ARR)."""
        return (self._arr - self._cnt) % (self._mask + 1) + 1

    def _next(self) -> tuple[int, bool]:
        """CK_CNT increments to the next overflow or compare match, and whether it is the overflow."""
        m = self._mask + 1
        j_overflow = self._to_overflow()
        j = j_overflow
        for i in range(4):
            if self._is_output(i):
                jm = (self._ccr[i] - self._cnt) % m
                if 0 < jm < j:
                    j = jm
        return j, j == j_overflow

    def _event_tick(self, j: int) -> int:
        return self._tick + (self._psc + 1) * j - self._phase

    def advance(self, now_ps: int) -> None:
        if self._hz is None:
            self._clock(now_ps)
        while self.cr1 & CR1_CEN:
            j, overflow = self._next()
            k = self._event_tick(j)
            t = self._time_of(k)
            if t > now_ps:
                break
            self._tick, self._phase = k, 0
            if overflow:
                self._cnt = 0
                self._update_event(by_counter=True)
            else:
                self._cnt = (self._cnt + j) & self._mask
            self._compare()
            self._changed(t)
        if self.cr1 & CR1_CEN:
            k = self._tick_at(now_ps)
            counted = self._phase + k - self._tick
            self._cnt = (self._cnt + counted // (self._psc + 1)) & self._mask
            self._phase, self._tick = counted % (self._psc + 1), k
        self._clock(now_ps)

    def next_change(self) -> int | None:
        """The next overflow or compare match: a flag, a preload, the output on its pin."""
        if not self.cr1 & CR1_CEN:
            return None
        return self._time_of(self._event_tick(self._next()[0]))

    def next_event(self) -> int | None:
        """A change that may raise the interrupt line: the next update when UIE (or any change
        when a compare interrupt is enabled); a compare that only moves a pin is not one."""
        if not self.cr1 & CR1_CEN or not self.dier & 0x5F:
            return None
        if self.dier & 0x5E or self.cr1 & CR1_UDIS:  # CCxIE, TIE; UDIS: judged change by change
            return self.next_change()
        return self._time_of(self._event_tick(self._to_overflow()))

    def _update_event(self, by_counter: bool) -> None:
        if self.cr1 & CR1_UDIS:
            return
        self._psc, self._arr = self.psc, self.arr
        for i in range(4):
            if self._preloaded(i):
                self._ccr[i] = self.ccr[i]
        if by_counter or not self.cr1 & CR1_URS:
            self.sr |= SR_UIF
        if self.cr1 & CR1_OPM:
            self.cr1 &= ~CR1_CEN

    def _compare(self) -> None:
        for i in range(4):
            if self._is_output(i) and self._cnt == self._ccr[i]:
                self.sr |= 2 << i  # CCxIF
                mode = self._ocm(i)
                if mode in (1, 2):
                    self._ref[i] = 1 if mode == 1 else 0
                elif mode == 3:
                    self._ref[i] ^= 1

    # ---- outputs ----

    def _oc_ref(self, i: int) -> int:
        mode = self._ocm(i)
        if mode == 6:
            return int(self._cnt < self._ccr[i])
        if mode == 7:
            return int(self._cnt >= self._ccr[i])
        return {4: 0, 5: 1}.get(mode, self._ref[i])

    def channel_level(self, channel: int) -> int | None:
        """The OCx output (channel 1..4): OCxREF xor CCxP while CCxE, else None (not driven)."""
        i = channel - 1
        if not (self.ccer >> (4 * i)) & 1 or not self._is_output(i):
            return None
        return self._oc_ref(i) ^ ((self.ccer >> (4 * i + 1)) & 1)

    def _changed(self, t: int) -> None:
        self._irq.set(self.sr & self.dier & 0x5F)
        for gpio, pin, _ in self._outputs.values():
            gpio.refresh(pin, t)

    # ---- registers ----

    def _word(self, reg: int) -> int:
        if reg == 0x00:
            return self.cr1
        if reg == 0x10:
            return self.sr
        if reg == 0x24:
            return self._cnt
        if reg in CCR_OFFSETS:
            return self.ccr[CCR_OFFSETS.index(reg)]
        return {0x04: self.cr2, 0x08: self.smcr, 0x0C: self.dier,
                0x18: self.ccmr[0], 0x1C: self.ccmr[1], 0x20: self.ccer,
                0x28: self.psc, 0x2C: self.arr, 0x48: self.dcr, 0x4C: self.dmar, 0x50: self.or_}.get(reg, 0)

    def read(self, offset: int, size: int) -> int:
        self.advance(self.machine.now_ps)
        return lane(self._word(offset & ~3), offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        now = self.machine.now_ps
        self.advance(now)
        reg = offset & ~3
        word = merge_write(self._word(reg), offset, size, value)
        if reg == 0x00:
            if word & CR1_CEN and not self.cr1 & CR1_CEN:
                self._tick = self._tick_at(now)  # the prescaler counter goes on from where it stopped
            self.cr1 = word & 0x3FF
        elif reg == 0x10:
            self.sr &= word | ~SR_RC_W0
        elif reg == 0x14:
            if word & EGR_UG:
                self._cnt, self._phase, self._tick = 0, 0, self._tick_at(now)
                self._update_event(by_counter=False)
            self.sr |= (word & 0x1E) | (SR_TIF if word & EGR_TG else 0)  # CCxG, TG
        elif reg in (0x18, 0x1C):
            for i in range(4):
                self._ref[i] = self._oc_ref(i)  # a mode change keeps the level OCxREF had
            self.ccmr[(reg - 0x18) // 4] = word & 0xFFFF
        elif reg == 0x24:
            self._cnt = word & self._mask
        elif reg == 0x28:
            self.psc = word & 0xFFFF
        elif reg == 0x2C:
            self.arr = word & self._mask
            if not self.cr1 & CR1_ARPE:
                self._arr = self.arr
        elif reg in CCR_OFFSETS:
            i = CCR_OFFSETS.index(reg)
            self.ccr[i] = word & self._mask
            if not self._preloaded(i):
                self._ccr[i] = self.ccr[i]
        else:
            masks = {0x04: 0xF8, 0x08: 0xFFF7, 0x0C: 0x5F5F, 0x20: 0xBBBB, 0x48: 0x1F1F, 0x4C: 0xFFFF, 0x50: 0x0CC0}
            if reg in masks:
                setattr(self, {0x04: "cr2", 0x08: "smcr", 0x0C: "dier", 0x20: "ccer", 0x48: "dcr",
                               0x4C: "dmar", 0x50: "or_"}[reg], word & masks[reg])
        self._changed(now)
        self.machine.reschedule()


class Tim2(GeneralPurposeTimer):
    name = "TIM2"
    base = 0x4000_0000
    bits = 32
    irq_number = 28
    clock_gate = ("APB1", 0)


class Tim3(GeneralPurposeTimer):
    """TIM3; the board passes outputs={3: (gpio_b, 0, 2)} for TIM3_CH3 on PB0 (AF2)."""
    name = "TIM3"
    base = 0x4000_0400
    bits = 16
    irq_number = 29
    clock_gate = ("APB1", 1)
