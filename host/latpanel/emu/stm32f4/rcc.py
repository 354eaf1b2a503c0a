"""RCC, reset and clock control, at 0x40023800 (RM0090 Rev 21 section 7; registers 7.3).

The oscillators start after their datasheet start-up times (DS8626 Rev 12): HSE only when the
board has a crystal (`hse_hz`; None: no crystal, HSERDY never sets), the PLLs lock only once their
input runs. SW switches SWS at once when the selected source is ready, otherwise when it becomes
ready (7.2.6). This model is the machine's `Clocks` (bus.py): SYSCLK, HCLK, PCLK1/2 and the timer
clocks follow CFGR (7.2: timers at 2 x PCLK when the APB prescaler is not 1).

Reset flags (7.3.21): a system reset (`reset()`) keeps them, a power reset sets exactly
PORRSTF|PINRSTF|BORRSTF (the register's reset value 0x0E000000); `note_reset(kind)` records why
the chip reset. Internal resets also set PINRSTF, because the reset circuit drives the NRST pin
for every source (7.1.2, figure 20: "The system reset signal provided to the device is output on
the NRST pin").

Not modelled: the clock security system, the ready interrupts of RCC_CIR (stored only), the
*LPENR sleep gating, the peripherals' reset by *RSTR (a `peripheral_reset(bus, bit)` callback is
called when a bit is set, for the board to wire)."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

HSI_HZ = 16_000_000  # 7.2.2
# DS8626 Rev 12: tsu(HSI) max 4 us (table 34), tSU(HSE) typ 2 ms for an 8 MHz crystal (table 32),
# tsu(LSI) max 40 us (table 35), tLOCK max 300 us at VCO 432 MHz (table 36 gives no typical)
STARTUP_PS = {"HSI": 4_000_000, "HSE": 2_000_000_000, "LSI": 40_000_000,
              "PLL": 300_000_000, "PLLI2S": 300_000_000}

CR_HSION, CR_HSIRDY, CR_HSEON, CR_HSERDY, CR_HSEBYP = 1 << 0, 1 << 1, 1 << 16, 1 << 17, 1 << 18
CR_PLLON, CR_PLLRDY, CR_PLLI2SON, CR_PLLI2SRDY = 1 << 24, 1 << 25, 1 << 26, 1 << 27
CR_WRITABLE = 0x0000_00F9 | CR_HSEON | CR_HSEBYP | (1 << 19) | CR_PLLON | CR_PLLI2SON
HSITRIM_RESET = 16 << 3  # RCC_CR reset 0x0000XX83: HSITRIM 16, HSIRDY, HSION; HSICAL taken as 0
PLLCFGR_SRC_HSE = 1 << 22
CSR_LSION, CSR_LSIRDY, CSR_RMVF = 1 << 0, 1 << 1, 1 << 24
RSTF = {"LPWR": 1 << 31, "WWDG": 1 << 30, "IWDG": 1 << 29, "SFT": 1 << 28, "POR": 1 << 27,
        "PIN": 1 << 26, "BOR": 1 << 25}
RESET_FLAGS = {"power": RSTF["POR"] | RSTF["PIN"] | RSTF["BOR"], "pin": RSTF["PIN"],
               "software": RSTF["SFT"] | RSTF["PIN"], "iwdg": RSTF["IWDG"] | RSTF["PIN"],
               "wwdg": RSTF["WWDG"] | RSTF["PIN"], "low_power": RSTF["LPWR"] | RSTF["PIN"]}

# plain read/write registers and their reset values (7.3.2-7.3.24, table 35)
PLAIN_RESET = {0x04: 0x2400_3010, 0x0C: 0, 0x10: 0, 0x14: 0, 0x18: 0, 0x20: 0, 0x24: 0,
               0x30: 0x0010_0000, 0x34: 0, 0x38: 0, 0x40: 0, 0x44: 0,
               0x50: 0x7E67_91FF, 0x54: 0x0000_00F1, 0x58: 0x0000_0001, 0x60: 0x36FE_C9FF,
               0x64: 0x0007_5F33, 0x80: 0, 0x84: 0x2000_3000}
ENR = {"AHB1": 0x30, "AHB2": 0x34, "AHB3": 0x38, "APB1": 0x40, "APB2": 0x44}
RSTR = {0x10: "AHB1", 0x14: "AHB2", 0x18: "AHB3", 0x20: "APB1", 0x24: "APB2"}
AHB_DIV = (1, 1, 1, 1, 1, 1, 1, 1, 2, 4, 8, 16, 64, 128, 256, 512)  # HPRE, 7.3.3
APB_DIV = (1, 1, 1, 1, 2, 4, 8, 16)                                 # PPRE1/PPRE2
SW_HSI, SW_HSE, SW_PLL = 0, 1, 2


class Rcc(Peripheral):
    name = "RCC"
    base = 0x4002_3800
    size = 0x400

    def __init__(self, machine, hse_hz: int | None = 8_000_000) -> None:
        self.hse_hz = hse_hz
        self.reset_flags = RESET_FLAGS["power"]  # power-on; reset() keeps them
        self.bdcr = 0                            # backup domain: not reset by a system reset
        self.peripheral_reset = None
        super().__init__(machine)

    # ---- reset and the oscillators ----

    def reset(self) -> None:
        now = self.machine.now_ps
        self._now = now
        self.regs = dict(PLAIN_RESET)
        self._frequency_key = None
        self.cr = CR_HSION | HSITRIM_RESET
        self.cfgr = 0          # SW and SWS: HSI (7.2.6: HSI after a system reset)
        self.lsion = False
        # when each oscillator is (or becomes) ready; None: off, or never (no input clock)
        self._ready_at = {"HSI": now, "HSE": None, "LSI": None, "PLL": None, "PLLI2S": None}
        self._on_at = {}

    def note_reset(self, kind: str) -> None:
        """Record the cause of the reset that is happening (RM0090 7.3.21): "power", "pin",
        "software" (SYSRESETREQ), "iwdg", "wwdg", "low_power"."""
        if kind not in RESET_FLAGS:
            raise ValueError(f"unknown reset kind {kind!r}")
        if kind == "power":
            self.reset_flags = RESET_FLAGS["power"]
            self.bdcr = 0  # no backup battery on the board: VDD and VBAT go together (7.1.3)
        else:
            self.reset_flags |= RESET_FLAGS[kind]

    def _ready(self, osc: str) -> bool:
        t = self._ready_at[osc]
        return t is not None and t <= self._now

    def _pll_input(self) -> str:
        return "HSE" if self.regs[0x04] & PLLCFGR_SRC_HSE else "HSI"

    def _start(self, osc: str, now: int) -> None:
        """Schedule an oscillator's ready time after it was switched on."""
        if osc == "HSE":
            # a crystal or, with HSEBYP, the board's external clock (7.2.1)
            self._ready_at[osc] = None if self.hse_hz is None else (
                now if self.cr & CR_HSEBYP else now + STARTUP_PS[osc])
        elif osc in ("PLL", "PLLI2S"):
            src = self._ready_at[self._pll_input()]
            self._ready_at[osc] = None if src is None else max(now, src) + STARTUP_PS[osc]
        else:
            self._ready_at[osc] = now + STARTUP_PS[osc]

    def _in_use(self) -> int:
        """CR enable bits that cannot be cleared while the source drives SYSCLK (7.3.1)."""
        sws = (self.cfgr >> 2) & 3
        keep = {SW_HSI: CR_HSION, SW_HSE: CR_HSEON}.get(sws, 0)
        if sws == SW_PLL:
            keep = CR_PLLON | (CR_HSEON if self._pll_input() == "HSE" else CR_HSION)
        return keep

    def _write_cr(self, value: int, now: int) -> None:
        old = self.cr
        self.cr = ((old & ~CR_WRITABLE) | (value & CR_WRITABLE)) | self._in_use()
        for osc, bit in (("HSI", CR_HSION), ("HSE", CR_HSEON), ("PLL", CR_PLLON),
                         ("PLLI2S", CR_PLLI2SON)):
            if self.cr & bit and not old & bit:
                self._start(osc, now)
            elif old & bit and not self.cr & bit:
                self._ready_at[osc] = None
        for pll, bit in (("PLL", CR_PLLON), ("PLLI2S", CR_PLLI2SON)):
            if self.cr & bit and self._ready_at[pll] is None:  # its input may have started now
                self._start(pll, now)

    def _switch(self) -> None:
        """SWS follows SW once the selected source is ready (7.2.6)."""
        sw = self.cfgr & 3
        if sw != (self.cfgr >> 2) & 3 and self._ready(("HSI", "HSE", "PLL")[sw]):
            self.cfgr = (self.cfgr & ~0xC) | (sw << 2)

    def advance(self, now_ps: int) -> None:
        self._now = now_ps
        self._switch()

    def next_event(self) -> int | None:
        sw = self.cfgr & 3
        if sw == (self.cfgr >> 2) & 3:
            return None
        t = self._ready_at[("HSI", "HSE", "PLL")[sw]]
        return t if t is not None and t > self._now else None

    # ---- registers ----

    def _word(self, offset: int) -> int:
        if offset == 0x00:
            ready = ((CR_HSIRDY if self._ready("HSI") else 0) | (CR_HSERDY if self._ready("HSE") else 0)
                     | (CR_PLLRDY if self._ready("PLL") else 0) | (CR_PLLI2SRDY if self._ready("PLLI2S") else 0))
            return self.cr | ready
        if offset == 0x08:
            return self.cfgr
        if offset == 0x70:
            return self.bdcr
        if offset == 0x74:
            return self.reset_flags | (CSR_LSION if self.lsion else 0) | (CSR_LSIRDY if self._ready("LSI") else 0)
        return self.regs.get(offset, 0)

    def read(self, offset: int, size: int) -> int:
        return lane(self._word(offset & ~3), offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        now = self._now = self.machine.now_ps
        reg = offset & ~3
        word = merge_write(self._word(reg), offset, size, value)
        if reg == 0x00:
            self._write_cr(word, now)
        elif reg == 0x08:
            sw = word & 3 if word & 3 != 3 else self.cfgr & 3  # 11: not allowed
            self.cfgr = (word & ~0xF) | (self.cfgr & 0xC) | sw
        elif reg == 0x70:
            self.bdcr = word
        elif reg == 0x74:
            if word & CSR_RMVF:
                self.reset_flags = 0
            if bool(word & CSR_LSION) != self.lsion:
                self.lsion = bool(word & CSR_LSION)
                self._ready_at["LSI"] = None
                if self.lsion:
                    self._start("LSI", now)
        elif reg in self.regs:
            rising = word & ~self.regs[reg]
            self.regs[reg] = word
            if reg in RSTR and rising and self.peripheral_reset is not None:
                for bit in range(32):
                    if rising >> bit & 1:
                        self.peripheral_reset(RSTR[reg], bit)
        self._switch()
        self.machine.reschedule()

    # ---- the Clocks protocol (bus.py) ----

    def pll_hz(self) -> int:
        """Main PLL output: input / M * N / P (7.3.2); 0 for the "wrong configuration" codes."""
        cfg = self.regs[0x04]
        m, n, p = cfg & 0x3F, (cfg >> 6) & 0x1FF, 2 * (((cfg >> 16) & 3) + 1)
        src = (self.hse_hz or 0) if self._pll_input() == "HSE" else HSI_HZ
        return src * n // (m * p) if m >= 2 and n >= 2 else 0

    def _frequencies(self) -> tuple[int, int, int, int, int, int]:
        """SYSCLK, HCLK, PCLK1, PCLK2 and the APB1/APB2 timer clocks: a function of CFGR (SWS and
        the prescalers) and PLLCFGR alone, so kept until one of them changes (every timer and the
        machine ask for them at each step)."""
        key = (self.cfgr, self.regs[0x04])
        if key != self._frequency_key:
            sws = (self.cfgr >> 2) & 3
            sysclk = self.pll_hz() if sws == SW_PLL else (self.hse_hz or 0) if sws == SW_HSE else HSI_HZ
            hclk = sysclk // AHB_DIV[(self.cfgr >> 4) & 0xF]
            div1, div2 = APB_DIV[(self.cfgr >> 10) & 7], APB_DIV[(self.cfgr >> 13) & 7]
            pclk1, pclk2 = hclk // div1, hclk // div2
            self._frequency_key = key
            self._frequency = (sysclk, hclk, pclk1, pclk2, pclk1 * (1 if div1 == 1 else 2),
                               pclk2 * (1 if div2 == 1 else 2))
        return self._frequency

    def sysclk_hz(self) -> int:
        return self._frequencies()[0]

    def hclk_hz(self) -> int:
        return self._frequencies()[1]

    def pclk1_hz(self) -> int:
        return self._frequencies()[2]

    def pclk2_hz(self) -> int:
        return self._frequencies()[3]

    def apb1_timer_hz(self) -> int:
        return self._frequencies()[4]

    def apb2_timer_hz(self) -> int:
        return self._frequencies()[5]

    def enabled(self, bus: str, bit: int) -> bool:
        return bool(self.regs[ENR[bus]] >> bit & 1)
