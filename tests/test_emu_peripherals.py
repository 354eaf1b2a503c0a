"""The STM32F405/407 peripheral models (latpanel.emu.stm32f4) against RM0090 and DS8626, on a small
fake machine: time set by the test, clocks from the RCC model, interrupt lines recorded, the pin
trace collected, a bytearray as the flash. Expected values are the manual's reset values and flag
sequences and the datasheet's timings, with the clock, baud and timer arithmetic done by hand in
each test."""
from __future__ import annotations

from fractions import Fraction

import pytest

from latpanel.emu.bus import Irq
from latpanel.emu.machine import Fault
from latpanel.emu.stm32f4 import (Dma2, FlashInterface, Gpio, Iwdg, Pwr, Rcc, Spi1, Tim2, Tim3, Usart1,
                                  device_signature)
from latpanel.emu.trace import Trace

US = 1_000_000          # ps
MS = 1_000 * US
S = 1_000 * MS


class FakeMachine:
    """The MachineView of bus.py, driven by the test."""

    def __init__(self) -> None:
        self.now_ps = 0
        self.clocks = None
        self.trace = Trace()
        self.pins: list = []
        self.shifts: list = []
        self.trace.on_pin(lambda port, pin, level, t: self.pins.append((port, pin, level, t)))
        self.trace.on_shift(lambda bits, t0, ps: self.shifts.append((bytes(bits), t0, ps)))
        self.flash = bytearray(b"\xff" * (1 << 20))
        self.sram = bytearray(128 * 1024)
        self.flash_changes: list = []
        self.resets: list = []
        self.irq_log: list = []
        self._irqs: dict = {}
        self.models: list = []

    def irq(self, number: int) -> Irq:
        if number not in self._irqs:
            self._irqs[number] = Irq(number, lambda n, level: self.irq_log.append((n, level, self.now_ps)))
        return self._irqs[number]

    def reschedule(self) -> None:
        pass

    def write_memory(self, address: int, data: bytes) -> None:
        assert 0x2000_0000 <= address and address + len(data) <= 0x2002_0000
        self.sram[address - 0x2000_0000:address - 0x2000_0000 + len(data)] = data

    def read_memory(self, address: int, size: int) -> bytes:
        if 0x2000_0000 <= address < 0x2002_0000:
            return bytes(self.sram[address - 0x2000_0000:address - 0x2000_0000 + size])
        return bytes(self.flash[address - 0x0800_0000:address - 0x0800_0000 + size])

    def flash_bytes(self) -> bytearray:
        return self.flash

    def flash_changed(self, offset: int, size: int) -> None:
        self.flash_changes.append((offset, size))

    def system_reset(self) -> None:
        self.resets.append(self.now_ps)

    def add(self, model):
        self.models.append(model)
        return model

    def run_to(self, t: int) -> None:
        """Emulated time moves on to t; every model is advanced at each of its own changes
        (next_change: events and the changes only a pin or a register shows, bus.py)."""
        assert t >= self.now_ps
        while True:
            due = [e for e in (m.next_change() for m in self.models) if e is not None and e <= t]
            if not due:
                break
            assert min(due) >= self.now_ps
            self.now_ps = min(due)
            for m in self.models:
                m.advance(self.now_ps)
        self.now_ps = t
        for m in self.models:
            m.advance(t)

    def rd(self, model, offset: int, size: int = 4, at: int | None = None) -> int:
        self.run_to(self.now_ps if at is None else at)
        return model.read(offset, size)

    def wr(self, model, offset: int, value: int, size: int = 4, at: int | None = None) -> None:
        self.run_to(self.now_ps if at is None else at)
        model.write(offset, size, value)


def board(hse_hz=8_000_000):
    m = FakeMachine()
    rcc = m.add(Rcc(m, hse_hz=hse_hz))
    m.clocks = rcc
    return m, rcc


# RCC offsets and bits (RM0090 7.3)
CR, PLLCFGR, CFGR, AHB1ENR, APB1ENR, APB2ENR, CSR = 0x00, 0x04, 0x08, 0x30, 0x40, 0x44, 0x74
HSEON, HSERDY, PLLON, PLLRDY = 1 << 16, 1 << 17, 1 << 24, 1 << 25
FIRMWARE_PLLCFGR_HSE = 8 | (336 << 6) | (0 << 16) | (1 << 22) | (7 << 24)  # clock.c: M 8, N 336, P 2, Q 7
FIRMWARE_PLLCFGR_HSI = 16 | (336 << 6) | (0 << 16) | (7 << 24)
PPRE1_DIV4, PPRE2_DIV2 = 5 << 10, 4 << 13


def firmware_clock(m, rcc) -> int:
    """clock.c's sequence with a crystal, each wait just long enough; returns the time it ends."""
    m.wr(rcc, CR, m.rd(rcc, CR) | HSEON)
    m.run_to(m.now_ps + 2 * MS)                      # DS8626 table 32: tSU(HSE) 2 ms
    m.wr(rcc, PLLCFGR, FIRMWARE_PLLCFGR_HSE)
    m.wr(rcc, CFGR, PPRE1_DIV4 | PPRE2_DIV2)
    m.wr(rcc, CR, m.rd(rcc, CR) | PLLON)
    m.run_to(m.now_ps + 300 * US)                    # DS8626 table 36: tLOCK max 300 us
    m.wr(rcc, CFGR, m.rd(rcc, CFGR) | 2)
    return m.now_ps


# ---------------------------------------------------------------- RCC, PWR

def test_rcc_reset_values_are_rm0090s():
    m, rcc = board()
    assert m.rd(rcc, CR) == 0x0000_0083            # 7.3.1 0x0000XX83, HSICAL taken as 0
    assert m.rd(rcc, PLLCFGR) == 0x2400_3010       # 7.3.2
    assert m.rd(rcc, CFGR) == 0                    # 7.3.3: HSI, every prescaler 1
    assert m.rd(rcc, AHB1ENR) == 0x0010_0000       # 7.3.10: CCMDATARAMEN
    assert m.rd(rcc, APB1ENR) == 0 and m.rd(rcc, APB2ENR) == 0
    assert m.rd(rcc, 0x50) == 0x7E67_91FF and m.rd(rcc, 0x60) == 0x36FE_C9FF and m.rd(rcc, 0x64) == 0x0007_5F33
    assert m.rd(rcc, 0x84) == 0x2000_3000          # PLLI2SCFGR
    assert m.rd(rcc, CSR) == 0x0E00_0000           # 7.3.21: BORRSTF, PINRSTF, PORRSTF at power-on
    assert m.rd(rcc, CR + 1, size=1) == 0x00 and m.rd(rcc, CR, size=1) == 0x83  # byte lanes
    assert (rcc.sysclk_hz(), rcc.hclk_hz(), rcc.pclk1_hz(), rcc.pclk2_hz()) == (16_000_000,) * 4
    assert rcc.apb1_timer_hz() == rcc.apb2_timer_hz() == 16_000_000  # APB prescaler 1: timers x1


def test_rcc_firmware_clock_tree_from_the_crystal():
    m, rcc = board()
    m.wr(rcc, CR, m.rd(rcc, CR) | HSEON, at=1 * MS)
    assert not m.rd(rcc, CR, at=3 * MS - 1) & HSERDY
    assert m.rd(rcc, CR, at=3 * MS) & HSERDY           # 2 ms after HSEON
    m.wr(rcc, PLLCFGR, FIRMWARE_PLLCFGR_HSE)
    m.wr(rcc, CFGR, PPRE1_DIV4 | PPRE2_DIV2)
    m.wr(rcc, CR, m.rd(rcc, CR) | PLLON, at=4 * MS)
    assert not m.rd(rcc, CR, at=4 * MS + 300 * US - 1) & PLLRDY
    assert m.rd(rcc, CR, at=4 * MS + 300 * US) & PLLRDY
    m.wr(rcc, CFGR, m.rd(rcc, CFGR) | 2)
    assert (m.rd(rcc, CFGR) >> 2) & 3 == 2             # SWS = PLL at once: the PLL is ready
    # 8 MHz / 8 * 336 / 2 = 168 MHz; AHB /1; APB1 /4 = 42 MHz, timers 84; APB2 /2 = 84 MHz, timers 168
    assert rcc.sysclk_hz() == rcc.hclk_hz() == 168_000_000
    assert rcc.pclk1_hz() == 42_000_000 and rcc.apb1_timer_hz() == 84_000_000
    assert rcc.pclk2_hz() == 84_000_000 and rcc.apb2_timer_hz() == 168_000_000
    # a source in use cannot be stopped (7.3.1): HSEON and PLLON stay
    m.wr(rcc, CR, 0)
    assert m.rd(rcc, CR) & (HSEON | PLLON) == HSEON | PLLON
    assert not rcc.enabled("APB2", 4)
    m.wr(rcc, APB2ENR, 1 << 4)
    assert rcc.enabled("APB2", 4) and not rcc.enabled("APB1", 0)


def test_rcc_without_a_crystal_hse_never_ready_and_the_hsi_fallback():
    m, rcc = board(hse_hz=None)
    m.wr(rcc, CR, m.rd(rcc, CR) | HSEON)
    m.wr(rcc, PLLCFGR, FIRMWARE_PLLCFGR_HSE)
    m.wr(rcc, CR, m.rd(rcc, CR) | PLLON)
    m.wr(rcc, CFGR, 2)                                  # select the PLL: not ready, no switch
    m.run_to(10 * S)
    assert not m.rd(rcc, CR) & (HSERDY | PLLRDY)
    assert (m.rd(rcc, CFGR) >> 2) & 3 == 0 and rcc.sysclk_hz() == 16_000_000
    # clock.c's fallback: HSE off, PLL from HSI with M = 16; the pending switch happens at lock
    m.wr(rcc, CFGR, 0)
    m.wr(rcc, CR, m.rd(rcc, CR) & ~(HSEON | PLLON))
    m.wr(rcc, PLLCFGR, FIRMWARE_PLLCFGR_HSI)
    t_on = m.now_ps
    m.wr(rcc, CR, m.rd(rcc, CR) | PLLON)
    m.wr(rcc, CFGR, 2)                                  # selected before it is ready (7.2.6)
    m.run_to(t_on + 300 * US - 1)
    assert (m.rd(rcc, CFGR) >> 2) & 3 == 0
    m.run_to(t_on + 300 * US)
    assert (m.rd(rcc, CFGR) >> 2) & 3 == 2
    assert rcc.sysclk_hz() == 16_000_000 // 16 * 336 // 2 == 168_000_000


def test_rcc_reset_flags():
    m, rcc = board()
    flags = lambda: m.rd(rcc, CSR) & 0xFE00_0000  # noqa: E731
    m.wr(rcc, CSR, 1 << 24)                              # RMVF
    assert flags() == 0
    rcc.note_reset("software")
    rcc.reset()                                          # a system reset keeps the flags
    assert flags() == (1 << 28) | (1 << 26)              # SFTRSTF, PINRSTF (NRST is driven, 7.1.2)
    m.wr(rcc, CSR, 1 << 24)
    rcc.note_reset("iwdg")
    rcc.reset()
    assert flags() == (1 << 29) | (1 << 26)              # IWDGRSTF
    rcc.note_reset("power")
    assert flags() == 0x0E00_0000
    with pytest.raises(ValueError):
        rcc.note_reset("brownout?")


def test_pwr_reset_values_and_vos():
    m, _ = board()
    pwr = m.add(Pwr(m))
    assert m.rd(pwr, 0x00) == 0x0000_4000                # 5.4.1: VOS = 1 (scale 1)
    assert m.rd(pwr, 0x04) & (1 << 14)                   # VOSRDY
    m.wr(pwr, 0x00, 0)
    assert m.rd(pwr, 0x00) == 0
    m.wr(pwr, 0x00, 1 << 14)
    assert m.rd(pwr, 0x00) == 1 << 14


# ---------------------------------------------------------------- FLASH interface

ACR, KEYR, SR, FCR = 0x00, 0x04, 0x0C, 0x10
KEY1, KEY2 = 0x4567_0123, 0xCDEF_89AB
LOCK, PG, SER, STRT, EOPIE, ERRIE = 1 << 31, 1, 2, 1 << 16, 1 << 24, 1 << 25
BSY, EOP, OPERR, PGPERR, PGSERR = 1 << 16, 1, 2, 1 << 6, 1 << 7


def flash_board():
    m, rcc = board()
    return m, m.add(FlashInterface(m))


def unlock(m, f):
    m.wr(f, KEYR, KEY1)
    m.wr(f, KEYR, KEY2)


def test_flash_unlock_and_lock():
    m, f = flash_board()
    assert m.rd(f, FCR) == 0x8000_0000 and m.rd(f, SR) == 0 and m.rd(f, ACR) == 0  # 3.9
    m.wr(f, FCR, PG)
    assert m.rd(f, FCR) == LOCK                           # locked: the write set nothing
    unlock(m, f)
    assert m.rd(f, FCR) == 0
    m.wr(f, FCR, PG)
    assert m.rd(f, FCR) == PG
    m.wr(f, FCR, LOCK)
    assert m.rd(f, FCR) == LOCK
    m.wr(f, FCR, PG)
    assert m.rd(f, FCR) == LOCK
    unlock(m, f)                                          # it can be unlocked again
    assert m.rd(f, FCR) == 0 and not f.key_fault


def test_flash_wrong_key_locks_until_reset():
    m, f = flash_board()
    m.wr(f, KEYR, KEY1)
    m.wr(f, KEYR, 0x1234_5678)
    assert f.key_fault                                    # the bus error of 3.6.1
    unlock(m, f)
    assert m.rd(f, FCR) == LOCK
    m.wr(f, FCR, PG)
    assert m.rd(f, FCR) == LOCK
    f.reset()
    unlock(m, f)
    assert m.rd(f, FCR) == 0 and not f.key_fault


def test_flash_sector_erase_takes_the_datasheet_time_then_reads_ff():
    m, f = flash_board()
    m.flash[:] = bytes(len(m.flash))                       # all programmed to 0
    unlock(m, f)
    m.wr(f, FCR, SER | (1 << 3))                           # sector 1 (16 KB), PSIZE x8
    t0 = 5 * MS
    m.wr(f, FCR, m.rd(f, FCR) | STRT, at=t0)
    assert m.rd(f, SR) & BSY and f.busy_until_ps() == t0 + 400 * MS   # DS8626 table 40: x8, 400 ms
    assert m.rd(f, SR, at=t0 + 400 * MS - 1) & BSY and m.flash[0x4000] == 0
    assert m.rd(f, SR, at=t0 + 400 * MS) == 0              # BSY clear, no EOP without EOPIE (3.9.5)
    assert m.rd(f, FCR) & STRT == 0 and f.busy_until_ps() is None
    assert m.flash[0x4000:0x8000] == b"\xff" * 0x4000
    assert m.flash[0x3FFF] == 0 and m.flash[0x8000] == 0   # the neighbours are untouched
    assert m.flash_changes == [(0x4000, 0x4000)]
    # sector 5 (128 KB) at x32 with EOPIE: 1 s, then EOP and the FLASH interrupt (IRQ 4)
    m.wr(f, FCR, (2 << 8) | SER | (5 << 3) | EOPIE)
    t1 = m.now_ps
    m.wr(f, FCR, m.rd(f, FCR) | STRT)
    assert m.rd(f, SR, at=t1 + 1 * S - 1) & BSY
    assert m.rd(f, SR, at=t1 + 1 * S) == EOP
    assert m.flash[0x20000:0x40000] == b"\xff" * 0x20000
    assert (4, True, t1 + 1 * S) in m.irq_log
    m.wr(f, SR, EOP)                                       # rc_w1
    assert m.rd(f, SR) == 0


def test_flash_byte_programming_ands_bits_after_16_us():
    m, f = flash_board()
    m.flash[0x8000] = 0xF5
    unlock(m, f)
    m.wr(f, FCR, PG)                                       # PSIZE x8
    t0 = 7 * MS
    m.run_to(t0)
    f.program(0x8000, 1, 0x3C)
    assert m.rd(f, SR) & BSY and f.busy_until_ps() == t0 + 16 * US   # tprog 16 us
    assert m.flash[0x8000] == 0xF5
    m.run_to(t0 + 16 * US)
    assert m.rd(f, SR) == 0
    assert m.flash[0x8000] == 0xF5 & 0x3C == 0x34          # only 1 -> 0; the 1s of 0x3C over 0s stay 0
    assert m.flash_changes == [(0x8000, 1)]


def test_flash_write_without_pg_or_of_the_wrong_size_changes_nothing():
    m, f = flash_board()
    f.program(0x8000, 1, 0x00)                             # locked
    assert m.rd(f, SR) == PGSERR and m.flash[0x8000] == 0xFF
    m.wr(f, SR, PGSERR)
    assert m.rd(f, SR) == 0
    unlock(m, f)
    f.program(0x8000, 1, 0x00)                             # unlocked, PG clear
    assert m.rd(f, SR) == PGSERR and f.busy_until_ps() is None
    m.wr(f, SR, 0xF3)
    m.wr(f, FCR, PG | ERRIE)                               # x8, a word write: parallelism error
    f.program(0x8000, 4, 0)
    assert m.rd(f, SR) == PGPERR | OPERR                   # OPERR only with ERRIE (3.9.5)
    assert m.flash[0x8000:0x8004] == b"\xff" * 4 and m.flash_changes == []


def test_flash_cache_reset_only_while_the_cache_is_disabled():
    m, f = flash_board()
    resets = []
    f.on_cache_reset = resets.append
    m.wr(f, ACR, 5 | (1 << 8) | (1 << 9) | (1 << 10))      # clock.c: 5 WS, PRFTEN, ICEN, DCEN
    assert m.rd(f, ACR) == 0x705
    m.wr(f, ACR, 0x705 | (1 << 11))                        # ICRST with ICEN set: not written (3.9.1)
    assert m.rd(f, ACR) == 0x705 and resets == []
    m.wr(f, ACR, 0x105)
    m.wr(f, ACR, 0x105 | (1 << 11) | (1 << 12))
    assert resets == ["I", "D"]


# ---------------------------------------------------------------- GPIO

MODER, OTYPER, OSPEEDR, PUPDR, IDR, ODR, BSRR, LCKR, AFRL = 0, 4, 8, 0xC, 0x10, 0x14, 0x18, 0x1C, 0x20


def test_gpio_reset_values_per_port_and_idr_pulls():
    m, _ = board()
    a, b, c = (m.add(Gpio(m, p)) for p in "ABC")
    assert [m.rd(a, r) for r in (MODER, OSPEEDR, PUPDR)] == [0xA800_0000, 0x0C00_0000, 0x6400_0000]
    assert [m.rd(b, r) for r in (MODER, OSPEEDR, PUPDR)] == [0x0000_0280, 0x0000_00C0, 0x0000_0100]
    assert [m.rd(c, r) for r in (MODER, OSPEEDR, PUPDR)] == [0, 0, 0]
    assert (a.base, b.base, c.base) == (0x4002_0000, 0x4002_0400, 0x4002_0800)
    # A: pull-ups on PA13 and PA15 (01), pull-down on PA14 (10); B: pull-up on PB4
    assert m.rd(a, IDR) == (1 << 13) | (1 << 15) and m.rd(b, IDR) == 1 << 4 and m.rd(c, IDR) == 0
    assert m.pins == []                                    # nothing drives a pin out of reset


def test_gpio_bsrr_set_wins_and_output_changes_are_traced():
    m, _ = board()
    b = m.add(Gpio(m, "B"))
    m.wr(b, BSRR, 1 << 5, at=1 * US)                       # PB5 is an input: no trace
    m.wr(b, MODER, m.rd(b, MODER) | (1 << 2), at=2 * US)   # PB1 output, ODR 0
    m.wr(b, BSRR, (1 << 1) | (1 << 17), at=3 * US)         # set and reset: set wins (8.4.7)
    assert m.rd(b, ODR) == (1 << 1) | (1 << 5) and m.rd(b, BSRR) == 0
    m.wr(b, BSRR, 1 << 1, size=2, at=4 * US, )             # lower half: set again, no change
    m.wr(b, BSRR + 2, 1 << 1, size=2, at=5 * US)           # upper half-word: BR1
    assert m.rd(b, ODR) == 1 << 5 and m.rd(b, IDR) & 0b10 == 0
    m.wr(b, MODER, m.rd(b, MODER) | (1 << 10), at=6 * US)  # PB5 output: it starts driving its 1
    assert m.pins == [("B", 1, 0, 2 * US), ("B", 1, 1, 3 * US), ("B", 1, 0, 5 * US), ("B", 5, 1, 6 * US)]
    m.wr(b, MODER, (m.rd(b, MODER) & ~(3 << 14)) | (2 << 14))  # PB7 AF, function 5
    m.wr(b, AFRL, 5 << 28)
    assert b.alternate(7) == 5 and b.alternate(1) is None and b.alternate(0) is None


def test_gpio_lckr_freezes_the_locked_pins():
    m, _ = board()
    c = m.add(Gpio(m, "C"))
    m.wr(c, MODER, 0b01)                                   # PC0 output
    for key in (1 << 16, 0, 1 << 16):                      # 8.4.8: 1, 0, 1 with the same pins
        m.wr(c, LCKR, key | 0b1)
    assert m.rd(c, LCKR) == (1 << 16) | 1                  # LCKK reads 1: locked
    m.wr(c, MODER, 0b0100)                                 # PC0 stays output, PC1 changes
    assert m.rd(c, MODER) == 0b0101


# ---------------------------------------------------------------- USART1

USR, UDR, UBRR, UCR1 = 0x00, 0x04, 0x08, 0x0C
UE, TE, RE, RXNEIE, OVER8 = 1 << 13, 1 << 3, 1 << 2, 1 << 5, 1 << 15
RXNE, TC, TXE, ORE = 1 << 5, 1 << 6, 1 << 7, 1 << 3


def usart_board():
    m, rcc = board()
    t = firmware_clock(m, rcc)                             # PCLK2 84 MHz
    sent = []
    u = m.add(Usart1(m, tx_sink=lambda byte, t_ps: sent.append((byte, t_ps))))
    return m, u, sent, t


def test_usart_tx_at_2_mbaud_from_84_mhz():
    m, u, sent, t = usart_board()
    assert m.rd(u, USR) == 0x00C0                          # 30.6.1: TXE, TC
    m.wr(u, UBRR, 42)                                      # 84 MHz / (16 x 2.625): 2 Mbaud, 500 ns a bit
    m.wr(u, UCR1, UE | TE | RE | RXNEIE, at=t)             # an idle frame first: 5 us
    m.wr(u, UDR, 0x55, at=t + 1 * US)                      # waits for the idle frame
    assert m.rd(u, USR) & (TXE | TC) == 0
    assert m.rd(u, USR, at=t + 5 * US) & TXE               # into the shift register at 5 us
    m.wr(u, UDR, 0xAA)                                     # shift register busy: TXE clear
    assert not m.rd(u, USR) & TXE
    assert m.rd(u, USR, at=t + 10 * US) & (TXE | TC) == TXE
    m.run_to(t + 15 * US - 1)
    assert not m.rd(u, USR) & TC
    m.run_to(t + 15 * US)
    assert m.rd(u, USR) & TC                               # the last frame is out
    assert sent == [(0x55, t + 10 * US), (0xAA, t + 15 * US)]  # 10 bit times a byte (8N1)
    m.wr(u, UDR, 0x01, at=t + 20 * US)                     # shift register empty: TXE again at once
    assert m.rd(u, USR) & (TXE | TC) == TXE
    m.run_to(t + 30 * US)
    assert sent[-1] == (0x01, t + 25 * US)


def test_usart_over8_divider():
    m, u, sent, t = usart_board()
    m.wr(u, UBRR, (2 << 4) | 5)                            # OVER8: USARTDIV = 2 + 5/8, 8 x 2.625 = 21 cycles a bit
    m.wr(u, UCR1, UE | TE | OVER8, at=t)                   # 84 MHz / 21 = 4 Mbaud: 2.5 us a frame
    m.wr(u, UDR, 0x42, at=t + 10 * US)
    m.run_to(t + 20 * US)
    assert sent == [(0x42, t + 12_500_000)]


def test_usart_rx_is_paced_at_the_baud_rate_and_drives_the_irq():
    m, u, sent, t = usart_board()
    m.wr(u, UBRR, 42)
    m.wr(u, UCR1, UE | TE | RE | RXNEIE, at=t)
    t0 = t + 100 * US
    m.run_to(t0)
    u.offer(b"\x01\x02\x03")
    assert not m.rd(u, USR, at=t0 + 5 * US - 1) & RXNE
    assert m.rd(u, USR, at=t0 + 5 * US) & RXNE and (37, True, t0 + 5 * US) in m.irq_log
    assert m.rd(u, UDR) == 0x01 and not m.rd(u, USR) & RXNE and m.irq_log[-1] == (37, False, t0 + 5 * US)
    assert m.rd(u, USR, at=t0 + 10 * US) & RXNE and m.rd(u, UDR) == 0x02
    assert m.rd(u, USR, at=t0 + 15 * US) & RXNE and m.rd(u, UDR) == 0x03
    assert not m.rd(u, USR, at=t0 + 100 * US) & RXNE


def test_usart_overrun_loses_the_new_byte_until_sr_then_dr_are_read():
    m, u, sent, t = usart_board()
    m.wr(u, UBRR, 42)
    m.wr(u, UCR1, UE | RE, at=t)
    m.run_to(t + 1 * US)
    u.offer(b"\x11\x22\x33")
    sr = m.rd(u, USR, at=t + 11 * US)                     # the second byte arrived with RXNE set
    assert sr & (RXNE | ORE) == RXNE | ORE
    assert m.rd(u, UDR) == 0x11                            # RDR kept the first byte
    assert not m.rd(u, USR) & (ORE | RXNE)                 # cleared by SR then DR
    assert m.rd(u, USR, at=t + 16 * US) & RXNE and m.rd(u, UDR) == 0x33  # 0x22 was lost
    m.wr(u, UCR1, UE)                                      # receiver off: offered bytes are lost
    u.offer(b"\x44")
    m.run_to(t + 100 * US)
    assert not m.rd(u, USR) & RXNE and u.rx_lost == 1


# ---------------------------------------------------------------- TIM2, TIM3

TCR1, TDIER, TSR, TEGR, TCCMR2, TCCER, TCNT, TPSC, TARR, TCCR3 = (
    0x00, 0x0C, 0x10, 0x14, 0x1C, 0x20, 0x24, 0x28, 0x2C, 0x3C)
CEN, URS, OPM, UIE, UIF, UG = 1, 4, 8, 1, 1, 1


def timer_board():
    m, rcc = board()
    t = firmware_clock(m, rcc)                             # APB1 timer clock 84 MHz
    return m, t


def test_tim3_one_pulse_pwm_on_ch3_gives_the_exact_oe_low_interval():
    m, t = timer_board()
    gpio_b = m.add(Gpio(m, "B"))
    tim = m.add(Tim3(m, outputs={3: (gpio_b, 0, 2)}))
    # drive.c scan_timer_init: PWM mode 1 with preload on CH3, active low, CCR3 = 0, UG, UIE
    m.wr(tim, TCR1, URS | OPM)
    m.wr(tim, TCCMR2, (6 << 4) | (1 << 3))
    m.wr(tim, TCCER, (1 << 8) | (1 << 9))
    m.wr(tim, TCCR3, 0)
    m.wr(tim, TEGR, UG)
    m.wr(tim, TDIER, UIE)
    m.wr(tim, TSR, 0)
    m.wr(gpio_b, BSRR, 1)                                  # OE high (dark), then output, then AF2
    m.wr(gpio_b, MODER, (m.rd(gpio_b, MODER) & ~3) | 1)
    m.wr(gpio_b, MODER, (m.rd(gpio_b, MODER) & ~3) | 2)
    m.wr(gpio_b, AFRL, 2)
    assert m.pins == [("B", 0, 1, t)]                      # the timer's output is high too: no edge
    # tim3_start(on 10 us, period 20 us) at 84 MHz, PSC 0: CCR3 = 840 ticks, ARR = 1680 - 1
    ts = t + 5 * US
    m.wr(tim, TCR1, URS | OPM, at=ts)
    m.wr(tim, TPSC, 0)
    m.wr(tim, TARR, 1679)
    m.wr(tim, TCCR3, 840)
    m.wr(tim, TEGR, UG)                                    # loads CCR3 = 840: CNT 0 < 840, OE low now
    m.wr(tim, TCCR3, 0)                                    # preload: dark after the update
    m.wr(tim, TSR, 0)
    m.wr(tim, TCR1, URS | OPM | CEN)
    assert m.rd(tim, TSR) == 0                             # URS: UG set no UIF
    assert not m.rd(tim, TSR, at=ts + 20 * US - 1) & UIF
    m.run_to(ts + 30 * US)
    assert m.pins == [("B", 0, 1, t), ("B", 0, 0, ts), ("B", 0, 1, ts + 10 * US)]  # 840 / 84 MHz
    assert m.rd(tim, TSR) & UIF and not m.rd(tim, TCR1) & CEN  # OPM: stopped at the update
    assert (29, True, ts + 20 * US) in m.irq_log           # 1680 / 84 MHz, UIE
    assert m.rd(tim, TCNT) == 0
    m.wr(tim, TSR, 0)
    assert m.irq_log[-1][:2] == (29, False)


def test_tim_urs_and_ug():
    m, t = timer_board()
    tim = m.add(Tim3(m))
    m.wr(tim, TARR, 0xFFFF)
    m.wr(tim, TCR1, CEN, at=t)
    assert m.rd(tim, TCNT, at=t + 1 * US) == 84            # 84 MHz, PSC 0
    m.wr(tim, TCR1, CEN | URS)
    m.wr(tim, TEGR, UG)
    assert m.rd(tim, TCNT) == 0 and m.rd(tim, TSR) == 0     # re-initialised, no UIF with URS = 1
    m.wr(tim, TCR1, CEN)
    m.wr(tim, TEGR, UG)
    assert m.rd(tim, TSR) == UIF                           # URS = 0: UG sets UIF
    assert m.rd(tim, TCNT, at=m.now_ps + 2 * US) == 168
    m.wr(tim, TSR, 0xFFFF ^ UIF)                           # rc_w0: writing 0 clears
    assert m.rd(tim, TSR) == 0


def test_tim2_prescaler_is_preloaded_until_the_update():
    m, t = timer_board()
    tim = m.add(Tim2(m))
    assert m.rd(tim, TARR) == 0xFFFF_FFFF                  # 18.4.12, 32 bits on TIM2
    m.wr(tim, TARR, 83, at=t)                              # 84 ticks: 1 us a period at 84 MHz
    m.wr(tim, TEGR, UG)
    m.wr(tim, TSR, 0)
    m.wr(tim, TCR1, CEN)
    assert m.rd(tim, TCNT, at=t + 500_000) == 42
    m.wr(tim, TPSC, 1)                                     # /2 from the next update on
    assert m.rd(tim, TCNT, at=t + 1 * US - 1) == 83 and not m.rd(tim, TSR) & UIF
    assert m.rd(tim, TSR, at=t + 1 * US) & UIF and m.rd(tim, TCNT) == 0
    m.wr(tim, TSR, 0)
    assert m.rd(tim, TCNT, at=t + 2 * US) == 42            # 84 CK_PSC edges at /2
    assert not m.rd(tim, TSR, at=t + 3 * US - 1) & UIF     # the second period lasts 2 us
    assert m.rd(tim, TSR, at=t + 3 * US) & UIF


# ---------------------------------------------------------------- SPI1

SCR1, SSR, SDR = 0x00, 0x08, 0x0C
BIDIMODE, BIDIOE, SSM, SSI, LSBFIRST, SPE, MSTR = 1 << 15, 1 << 14, 1 << 9, 1 << 8, 1 << 7, 1 << 6, 1 << 2
STXE, SBSY = 1 << 1, 1 << 7


def test_spi_byte_timing_and_bit_order():
    m, _ = board()                                         # HSI: PCLK2 16 MHz
    spi = m.add(Spi1(m))
    assert m.rd(spi, SSR) == 0x0002                        # 28.5.3
    cr1 = BIDIMODE | BIDIOE | SSM | SSI | LSBFIRST | (1 << 3) | MSTR  # drive.c: BR = 1, PCLK2 / 4
    m.wr(spi, SCR1, cr1)
    m.wr(spi, SCR1, cr1 | SPE)
    t0 = 3 * US
    m.wr(spi, SDR, 0x01, size=1, at=t0)
    assert m.rd(spi, SSR) & (STXE | SBSY) == STXE | SBSY   # into the shift register at once
    m.wr(spi, SDR, 0xC4, size=1)
    assert not m.rd(spi, SSR) & STXE
    m.run_to(t0 + 4 * US - 1)
    assert m.rd(spi, SSR) & SBSY
    m.run_to(t0 + 4 * US)                                  # 2 x 8 bits x 4 cycles / 16 MHz, no gap
    assert m.rd(spi, SSR) == STXE                          # not BSY; transmit-only: no RXNE
    assert m.shifts == [(bytes([1, 0, 0, 0, 0, 0, 0, 0]), t0, 250_000),
                        (bytes([0, 0, 1, 0, 0, 0, 1, 1]), t0 + 2 * US, 250_000)]
    m.wr(spi, SCR1, (cr1 | SPE) & ~LSBFIRST)
    m.wr(spi, SDR, 0xC4, size=1, at=20 * US)
    m.run_to(30 * US)
    assert m.shifts[-1] == (bytes([1, 1, 0, 0, 0, 1, 0, 0]), 20 * US, 250_000)  # MSB first


def test_spi_back_to_back_at_84_mhz_stays_on_the_exact_clock():
    m, rcc = board()
    t = firmware_clock(m, rcc)                             # PCLK2 84 MHz
    spi = m.add(Spi1(m))
    m.wr(spi, SCR1, BIDIMODE | BIDIOE | SSM | SSI | LSBFIRST | (1 << 3) | MSTR | SPE)
    m.wr(spi, SDR, 0xFF, size=1, at=t)
    for k in range(1, 40):                                 # refill as soon as TXE is set
        while not m.rd(spi, SSR) & STXE:
            assert spi.next_event() is None  # no interrupt enabled: polling needs no event
            m.run_to(spi.frame_end())
        m.wr(spi, SDR, k, size=1)
    m.run_to(t + 1 * MS)
    byte_s = Fraction(8 * 4, 84_000_000)                   # 8 bits of 4 PCLK2 cycles
    for k, (bits, t0, ps_per_bit) in enumerate(m.shifts):
        assert abs(t0 - (t + k * byte_s * 10 ** 12)) < 1   # exact to the picosecond, no drift
        assert ps_per_bit == 47_619                        # 4e12 / 84e6 = 47 619.05 ps
    assert len(m.shifts) == 40


def test_spi_mode_fault_with_software_nss_low():
    m, _ = board()
    spi = m.add(Spi1(m))
    m.wr(spi, SCR1, SSM | MSTR | SPE)                      # SSI = 0: NSS low on a master (28.3.10)
    assert m.rd(spi, SSR) & (1 << 5) and m.rd(spi, SCR1) & (SPE | MSTR) == 0
    m.wr(spi, SCR1, SSM | SSI | MSTR)                      # SR read then CR1 write clears MODF
    assert not m.rd(spi, SSR) & (1 << 5)


# ---------------------------------------------------------------- DMA2 into SPI1

# RM0090 10.5: LISR 0x00, LIFCR 0x08; stream 3 at 0x10 + 3 * 0x18: CR, NDTR, PAR, M0AR, M1AR, FCR
LISR, LIFCR = 0x00, 0x08
S3CR, S3NDTR, S3PAR, S3M0AR, S3FCR = 0x58, 0x5C, 0x60, 0x64, 0x6C
EN, TCIE = 1, 1 << 4
M2P_BYTES = (3 << 25) | (1 << 10) | (1 << 6)     # channel 3, MINC, DIR = memory to peripheral
TCIF3, HTIF3, TEIF3 = 1 << 27, 1 << 26, 1 << 25  # stream 3's flags from bit 22 (10.5.1)
TXDMAEN = 1 << 1


def spi_with_dma():
    m, _ = board()                                         # HSI: PCLK2 16 MHz, 4 cycles a bit: 2 us a byte
    spi = m.add(Spi1(m))
    dma = m.add(Dma2(m, spi))
    m.wr(spi, SCR1, BIDIMODE | BIDIOE | SSM | SSI | LSBFIRST | (1 << 3) | MSTR | SPE)
    m.wr(spi, 0x04, TXDMAEN)                               # SPI_CR2
    m.wr(dma, S3PAR, 0x4001_300C)                          # SPI1_DR
    return m, spi, dma


def test_dma2_reset_values_are_rm0090s():
    m, spi, dma = spi_with_dma()
    assert [m.rd(dma, r) for r in (LISR, 0x04, S3CR, S3NDTR, S3M0AR)] == [0, 0, 0, 0, 0]
    assert m.rd(dma, S3FCR) == 0x21                        # 10.5.10: FS = 100 (empty), FTH = 01


def test_dma_burst_into_spi1_follows_the_tx_buffer():
    m, spi, dma = spi_with_dma()
    m.sram[0x100:0x105] = bytes([0x01, 0x80, 0xFF, 0x00, 0x55])
    m.wr(dma, S3M0AR, 0x2000_0100)
    m.wr(dma, S3NDTR, 5)
    t0 = 10 * US
    m.wr(dma, S3CR, M2P_BYTES | TCIE | EN, at=t0)
    # Byte 0 goes into the idle shift register and byte 1 into the TX buffer at once; byte k >= 2
    # follows when byte k - 2 has left (28.3.9 with 10.3.5): written at t0, t0, t0 + 2, + 4, + 6 us.
    assert m.rd(dma, S3NDTR) == 3 and m.rd(dma, S3CR) & EN
    assert m.rd(spi, SSR) & (STXE | SBSY) == SBSY          # TX buffer full, shifting
    m.run_to(t0 + 2 * US)
    assert m.rd(dma, S3NDTR) == 2 and m.rd(dma, LISR) == HTIF3   # 3 of 5 items gone: past half
    m.run_to(t0 + 6 * US - 1)
    assert m.rd(dma, S3NDTR) == 1 and not m.irq_log
    m.run_to(t0 + 6 * US)                                  # the last byte written: TCIF, EN cleared
    assert m.rd(dma, S3NDTR) == 0 and not m.rd(dma, S3CR) & EN
    assert m.rd(dma, LISR) == TCIF3 | HTIF3
    assert m.irq_log == [(59, True, t0 + 6 * US)]          # DMA2 stream 3 = IRQ 59 (table 61)
    assert not m.rd(spi, SSR) & STXE                       # byte 4 still waits in the TX buffer
    m.run_to(t0 + 8 * US)
    assert m.rd(spi, SSR) & (STXE | SBSY) == STXE | SBSY
    m.run_to(t0 + 10 * US)
    assert m.rd(spi, SSR) == STXE                          # 5 bytes x 2 us, back to back
    lsb_first = [(b >> k) & 1 for b in (0x01, 0x80, 0xFF, 0x00, 0x55) for k in range(8)]
    assert m.shifts == [(bytes(lsb_first), t0, 250_000)]
    m.wr(dma, LIFCR, 0x3D << 22)                           # write 1 to clear (10.5.3)
    assert m.rd(dma, LISR) == 0 and m.irq_log[-1] == (59, False, t0 + 10 * US)


def test_dma_stopped_by_software_sends_what_it_wrote_and_keeps_the_rest():
    m, spi, dma = spi_with_dma()
    m.wr(dma, S3M0AR, 0x2000_0000)
    m.wr(dma, S3NDTR, 8)
    t0 = 5 * US
    m.wr(dma, S3CR, M2P_BYTES | EN, at=t0)
    m.wr(dma, S3NDTR, 99)                                  # 10.5.6: read-only while EN is set
    m.wr(dma, S3CR, M2P_BYTES, at=t0 + 3 * US)             # bytes 0, 1, 2 written by then
    assert m.rd(dma, S3NDTR) == 5 and m.rd(dma, LISR) & TCIF3   # 10.3.17: TCIF when it stops
    m.run_to(t0 + 20 * US)
    assert len(m.shifts) == 1 and len(m.shifts[0][0]) == 24 and m.rd(spi, SSR) == STXE


def test_dma_from_the_ccm_is_a_transfer_error():
    m, spi, dma = spi_with_dma()
    m.wr(dma, S3M0AR, 0x1000_0000)                         # CCM: the DMA has no path to it (2.3.1)
    m.wr(dma, S3NDTR, 4)
    m.wr(dma, S3CR, M2P_BYTES | EN, at=US)
    assert m.rd(dma, LISR) == TEIF3 and not m.rd(dma, S3CR) & EN
    m.run_to(100 * US)
    assert m.shifts == []


# ---------------------------------------------------------------- DMA2 from USART1

# stream 2 at 0x10 + 2 * 0x18 (10.5): CR, NDTR, PAR, M0AR; its flags from bit 16 of LISR (10.5.1)
S2CR, S2NDTR, S2PAR, S2M0AR = 0x40, 0x44, 0x48, 0x4C
P2M_BYTES = (4 << 25) | (1 << 10)                # channel 4 (USART1_RX, table 43), MINC, DIR = 00
CIRC = 1 << 8
TEIF2, HTIF2, TCIF2 = 1 << 19, 1 << 20, 1 << 21
UCR3, DMAR = 0x14, 1 << 6


def usart_with_dma(items: int = 4, at: int = 0x2000_0200):
    m, u, sent, t = usart_board()
    spi = m.add(Spi1(m))
    dma = m.add(Dma2(m, spi, u))
    m.wr(u, UBRR, 42)                                      # 2 Mbaud from 84 MHz: 5 us a byte (8N1)
    m.wr(u, UCR3, DMAR)
    m.wr(u, UCR1, UE | RE, at=t)
    m.wr(dma, S2PAR, 0x4001_1004)                          # USART1_DR
    m.wr(dma, S2M0AR, at)
    m.wr(dma, S2NDTR, items)
    return m, u, dma, t


def test_usart_bytes_go_by_dma_into_a_circular_ring_with_no_overrun():
    m, u, dma, t = usart_with_dma()
    m.wr(dma, S2CR, P2M_BYTES | CIRC | EN, at=t)
    t0 = t + 10 * US
    m.run_to(t0)
    u.offer(bytes([0x10, 0x20, 0x30, 0x40, 0x50, 0x60]))  # arriving at t0 + 5, 10, ... 30 us
    assert m.rd(dma, S2NDTR, at=t0 + 5 * US - 1) == 4 and m.sram[0x200] == 0
    assert m.rd(dma, S2NDTR, at=t0 + 5 * US) == 3 and m.sram[0x200] == 0x10
    assert m.rd(dma, S2NDTR, at=t0 + 10 * US) == 2 and m.rd(dma, LISR) == HTIF2  # half of 4 items
    # the fourth byte: TCIF, and circular mode reloads NDTR and goes on from M0AR (10.3.9)
    assert m.rd(dma, S2NDTR, at=t0 + 20 * US) == 4 and m.rd(dma, LISR) == HTIF2 | TCIF2
    assert bytes(m.sram[0x200:0x204]) == bytes([0x10, 0x20, 0x30, 0x40])
    assert m.rd(dma, S2NDTR, at=t0 + 30 * US) == 2
    assert bytes(m.sram[0x200:0x204]) == bytes([0x50, 0x60, 0x30, 0x40])
    # the DMA read DR for every byte: the CPU never did, and no overrun, no RXNE left behind
    assert not m.rd(u, USR) & (RXNE | ORE) and u.rx_lost == 0
    assert not m.irq_log                                   # no interrupt enabled, none raised


def test_usart_dma_without_circular_mode_stops_after_its_items():
    m, u, dma, t = usart_with_dma(items=2)
    m.wr(dma, S2CR, P2M_BYTES | EN, at=t)
    m.run_to(t + 1 * US)
    u.offer(bytes([0xA1, 0xA2, 0xA3, 0xA4]))
    m.run_to(t + 11 * US)                                  # two bytes: TCIF, EN cleared (10.3.17)
    assert m.rd(dma, S2NDTR) == 0 and not m.rd(dma, S2CR) & EN and m.rd(dma, LISR) & TCIF2
    assert bytes(m.sram[0x200:0x203]) == bytes([0xA1, 0xA2, 0x00])
    # nobody takes the next bytes: RXNE for the third, ORE for the fourth (30.3.3)
    assert m.rd(u, USR, at=t + 21 * US) & (RXNE | ORE) == RXNE | ORE and m.rd(u, UDR) == 0xA3


def test_usart_dma_started_late_takes_the_byte_already_waiting_in_rdr():
    m, u, dma, t = usart_with_dma()
    u.offer(b"\x5a")
    assert m.rd(u, USR, at=t + 10 * US) & RXNE           # no stream yet: RXNE, the byte in RDR
    m.wr(dma, S2CR, P2M_BYTES | CIRC | EN)                 # DMAR requests while RXNE is set
    assert m.sram[0x200] == 0x5A and m.rd(dma, S2NDTR) == 3 and not m.rd(u, USR) & RXNE


def test_usart_dma_into_the_ccm_is_a_transfer_error():
    m, u, dma, t = usart_with_dma(at=0x1000_0000)          # CCM: no DMA path to it (RM0090 2.3.1)
    m.wr(dma, S2CR, P2M_BYTES | CIRC | EN, at=t)
    assert m.rd(dma, LISR) == TEIF2 and not m.rd(dma, S2CR) & EN
    u.offer(b"\x01")
    assert m.rd(u, USR, at=t + 10 * US) & RXNE             # the byte stays in the USART


def test_dma_set_up_for_what_is_not_modelled_stops_with_a_fault():
    m, spi, dma = spi_with_dma()
    m.wr(dma, S3M0AR, 0x2000_0000)
    m.wr(dma, S3NDTR, 4)
    with pytest.raises(Fault, match="memory-to-peripheral"):
        m.wr(dma, S3CR, (3 << 25) | (1 << 10) | EN)        # DIR = 00: peripheral to memory
    m2, spi2, dma2 = spi_with_dma()
    m2.wr(spi2, 0x04, 0)                                   # TXDMAEN clear: nothing would ever ask
    m2.wr(dma2, S3NDTR, 4)
    m2.wr(dma2, S3M0AR, 0x2000_0000)
    with pytest.raises(Fault, match="TXDMAEN"):
        m2.wr(dma2, S3CR, M2P_BYTES | EN)


# ---------------------------------------------------------------- IWDG

KR, PR, RLR, ISR = 0x00, 0x04, 0x08, 0x0C


def test_iwdg_timeout_resets_and_flags_it():
    m, rcc = board()
    iwdg = m.add(Iwdg(m, rcc=rcc))
    assert (m.rd(iwdg, PR), m.rd(iwdg, RLR), m.rd(iwdg, ISR)) == (0, 0xFFF, 0)  # 19.4
    m.wr(rcc, CSR, 1 << 24)
    m.wr(iwdg, PR, 4)                                      # locked: ignored
    assert m.rd(iwdg, PR) == 0
    m.wr(iwdg, KR, 0x5555)                                 # system.c: unlock, /64, 4095
    m.wr(iwdg, PR, 4)
    m.wr(iwdg, RLR, 4095)
    assert m.rd(iwdg, ISR) == 0b11                         # PVU, RVU: five LSI cycles
    assert m.rd(iwdg, ISR, at=156_250_000 - 1) == 0b11 and m.rd(iwdg, ISR, at=156_250_000) == 0
    t0 = 1 * MS
    m.wr(iwdg, KR, 0xCCCC, at=t0)
    m.wr(iwdg, KR, 0xAAAA)
    timeout = t0 + 64 * 4096 * S // 32_000                 # /64 x (4095 + 1) at 32 kHz: 8.192 s
    m.run_to(timeout - 1)
    assert m.resets == []
    m.run_to(timeout + 1 * S)
    assert m.resets == [timeout]
    assert m.rd(rcc, CSR) & 0xFE00_0000 == (1 << 29) | (1 << 26)  # IWDGRSTF (and PINRSTF)


def test_iwdg_cannot_be_stopped_except_by_reset():
    m, rcc = board()
    iwdg = m.add(Iwdg(m, rcc=rcc))
    m.wr(iwdg, KR, 0xCCCC, at=0)                           # from 0xFFF at /4: 4 x 4096 / 32 kHz
    for key in (0x0000, 0x5555, 0x1234):
        m.wr(iwdg, KR, key)
    m.run_to(1 * S)
    assert m.resets == [512 * MS]
    iwdg.reset()
    m.run_to(10 * S)
    assert m.resets == [512 * MS]


# ---------------------------------------------------------------- system memory

def test_device_signature_has_the_uid_and_f_size():
    sig = device_signature(uid=bytes(range(12)))
    assert len(sig) == 0x1FFF7A24 - 0x1FFF7A10
    assert sig[:12] == bytes(range(12))                    # 39.1: 96 bits at 0x1FFF7A10
    assert sig[0x12:0x14] == (1024).to_bytes(2, "little")  # 39.2: F_SIZE at 0x1FFF7A22, in KB
    with pytest.raises(ValueError):
        device_signature(uid=b"short")
