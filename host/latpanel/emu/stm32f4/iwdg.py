"""IWDG, the independent watchdog, at 0x40003000 (RM0090 Rev 21 section 19; registers 19.4).

KR: 0xCCCC starts the watchdog, the counter counting down from 0xFFF; 0xAAAA reloads it with RLR;
0x5555 unlocks PR and RLR, any other key locks them again (19.3.2). Once started it cannot be
stopped; only a reset does (`reset()`). The counter runs at f_LSI / 4 x 2^PR with f_LSI = 32 kHz
(DS8626 Rev 12 table 35, typical), and the reset comes (RLR + 1) counter periods after the reload:
the timeout table of 19.3.3 (PR = 0: 0.125 ms for RL = 0, 512 ms for RL = 0xFFF). Then the RCC's
IWDGRSTF is set (`rcc.note_reset("iwdg")`) and the machine resets the system.

A PR or RLR write takes effect after the update into the LSI domain, while SR.PVU / SR.RVU is set,
"up to five LSI cycles" (19.4.4; taken as exactly five); a write during its update is ignored
("can be updated only when PVU bit is reset"). The LSI is treated as running from the write on.
Not modelled: the hardware watchdog option (WDG_SW = 0 starts it at reset), LSI forced on in RCC_CSR."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

LSI_HZ = 32_000
PS_PER_S = 10 ** 12
UPDATE_PS = 5 * PS_PER_S // LSI_HZ
KEY_START, KEY_RELOAD, KEY_UNLOCK = 0xCCCC, 0xAAAA, 0x5555
SR_PVU, SR_RVU = 1, 2


class Iwdg(Peripheral):
    name = "IWDG"
    base = 0x4000_3000
    size = 0x400

    def __init__(self, machine, rcc=None) -> None:
        self._rcc = rcc  # None: the machine's clocks, which the RCC model is
        super().__init__(machine)

    def reset(self) -> None:
        self.pr, self.rlr = 0, 0xFFF        # what the counter uses
        self._pending: dict = {}            # "pr"/"rlr" -> (effective at, value)
        self._unlocked = False
        self.running = False
        self._t0, self._c0 = 0, 0xFFF      # counter value _c0 at _t0, counting down

    def _period_ps(self) -> int:
        """One counter period, in ps times LSI_HZ (kept exact)."""
        return (4 << min(self.pr, 6)) * PS_PER_S

    def _counter_at(self, t: int) -> int:
        return self._c0 - (t - self._t0) * LSI_HZ // self._period_ps()

    def timeout_ps(self) -> int | None:
        """When the watchdog resets the chip, at the current prescaler."""
        if not self.running:
            return None
        return self._t0 + -(-(self._c0 + 1) * self._period_ps() // LSI_HZ)

    def next_event(self) -> int | None:
        times = [t for t, _ in self._pending.values()]
        if self.running:
            times.append(self.timeout_ps())
        return min(times) if times else None

    def advance(self, now_ps: int) -> None:
        while True:
            updates = sorted((t, name) for name, (t, _) in self._pending.items() if t <= now_ps)
            timeout = self.timeout_ps()
            if updates and (timeout is None or updates[0][0] <= timeout):
                t, name = updates[0]
                if self.running:  # the counter goes on from its value then, at the new rate
                    self._t0, self._c0 = t, self._counter_at(t)
                setattr(self, name, self._pending.pop(name)[1])
            elif timeout is not None and timeout <= now_ps:
                self.running = False
                rcc = self._rcc if self._rcc is not None else self.machine.clocks
                if hasattr(rcc, "note_reset"):
                    rcc.note_reset("iwdg")
                self.machine.system_reset()
                return
            else:
                return

    def read(self, offset: int, size: int) -> int:
        reg = offset & ~3
        word = {0x04: self.pr, 0x08: self.rlr}.get(reg, 0)  # KR is write-only
        if reg == 0x0C:
            word = (SR_PVU if "pr" in self._pending else 0) | (SR_RVU if "rlr" in self._pending else 0)
        elif reg in (0x04, 0x08):
            name = "pr" if reg == 0x04 else "rlr"
            word = self._pending[name][1] if name in self._pending else word
        return lane(word, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        now = self.machine.now_ps
        reg = offset & ~3
        word = merge_write(0, offset, size, value)
        if reg == 0x00:
            key = word & 0xFFFF
            self._unlocked = key == KEY_UNLOCK
            if key == KEY_START and not self.running:
                self.running, self._t0, self._c0 = True, now, 0xFFF
            elif key == KEY_RELOAD and self.running:
                self._t0, self._c0 = now, self.rlr
        elif reg in (0x04, 0x08) and self._unlocked:
            name, mask = ("pr", 7) if reg == 0x04 else ("rlr", 0xFFF)
            if name not in self._pending:
                self._pending[name] = (now + UPDATE_PS, word & mask)
        self.machine.reschedule()
