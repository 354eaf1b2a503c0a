"""SPI1 at 0x40013000, IRQ 35, on APB2 (RM0090 Rev 21 section 28; registers 28.5), master mode.

A DR write fills the TX buffer (TXE clear); with SPE and MSTR the buffer moves into the shift
register as soon as that is free (TXE set again) and its 8 (DFF = 0) or 16 bits leave MOSI at
f_PCLK2 / 2^(BR+1) per bit (28.5.1), LSB first with LSBFIRST. A frame written while the previous
one shifts follows it without a gap; BSY stays set from the first bit to the end of the last
(28.3.7). Each frame goes to machine.trace.shift(bits, t0_ps, ps_per_bit) when its last bit is
out; t0 and the frame ends are exact to the picosecond on the PCLK2 grid of the burst, ps_per_bit
is rounded to the nearest picosecond.

In full duplex (BIDIMODE = 0, RXONLY = 0) every frame also receives one from MISO, which nothing
drives here (reads 0): RXNE, and OVR when RXNE was still set (the new frame is lost; OVR clears on
a DR read followed by an SR read). BIDIMODE with BIDIOE = 1 is transmit-only: nothing received.
A master whose software NSS is low (SSM = 1, SSI = 0) gets a mode fault (28.3.10: MODF, SPE and
MSTR cleared; MODF clears on an SR read followed by a CR1 write). Not modelled: slave mode,
receive-only and bidirectional receive, CRC, TI frame format, I2S, DMA requests."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

CR1_MSTR, CR1_SPE, CR1_LSBFIRST, CR1_SSI, CR1_SSM = 1 << 2, 1 << 6, 1 << 7, 1 << 8, 1 << 9
CR1_RXONLY, CR1_DFF, CR1_BIDIOE, CR1_BIDIMODE = 1 << 10, 1 << 11, 1 << 14, 1 << 15
CR2_ERRIE, CR2_RXNEIE, CR2_TXEIE = 1 << 5, 1 << 6, 1 << 7
SR_RXNE, SR_TXE, SR_CRCERR, SR_MODF, SR_OVR, SR_BSY = 1, 2, 1 << 4, 1 << 5, 1 << 6, 1 << 7
PS_PER_S = 10 ** 12


class Spi1(Peripheral):
    name = "SPI1"
    base = 0x4001_3000
    size = 0x400
    clock_gate = ("APB2", 12)
    irq_number = 35

    def __init__(self, machine) -> None:
        self._irq = machine.irq(self.irq_number)
        super().__init__(machine)

    def reset(self) -> None:
        self.cr1 = self.cr2 = 0
        self.flags = 0          # RXNE, CRCERR, MODF, OVR (TXE and BSY follow the buffers)
        self.crcpr, self.i2scfgr, self.i2spr = 7, 0, 2
        self._txbuf = None
        self._rdr = 0
        self._frame = None      # (value, nbits, t0, end, ps_per_bit) of the frame being shifted
        self._burst = None      # (t_start, pclk2_hz, cycles so far): back-to-back frames
        self._dr_read = self._modf_seen = False
        self._irq.set(False)

    def _sr(self) -> int:
        return self.flags | (SR_TXE if self._txbuf is None else 0) | (SR_BSY if self._frame else 0)

    def _running(self) -> bool:
        return bool(self.cr1 & CR1_SPE and self.cr1 & CR1_MSTR)

    def _take(self, t: int) -> None:
        """TX buffer into the shift register, continuing the burst when the last frame ends at t."""
        if self._frame is not None or self._txbuf is None or not self._running():
            return
        hz = self.machine.clocks.pclk2_hz()
        cycles_per_bit = 2 << ((self.cr1 >> 3) & 7)
        nbits = 16 if self.cr1 & CR1_DFF else 8
        if self._burst is None or self._burst[1] != hz or self._at(self._burst) != t:
            self._burst = (t, hz, 0)
        start, _, cycles = self._burst
        self._burst = (start, hz, cycles + nbits * cycles_per_bit)
        self._frame = (self._txbuf, nbits, t, self._at(self._burst), (cycles_per_bit * PS_PER_S + hz // 2) // hz)
        self._txbuf = None

    @staticmethod
    def _at(burst) -> int:
        start, hz, cycles = burst
        return start + -(-cycles * PS_PER_S // hz)

    def advance(self, now_ps: int) -> None:
        while self._frame is not None and self._frame[3] <= now_ps:
            value, nbits, t0, end, ps_per_bit = self._frame
            self._frame = None
            order = range(nbits) if self.cr1 & CR1_LSBFIRST else range(nbits - 1, -1, -1)
            self.machine.trace.shift(bytes((value >> k) & 1 for k in order), t0, ps_per_bit)
            if not self.cr1 & (CR1_BIDIMODE | CR1_RXONLY):  # full duplex: a frame came in on MISO
                if self.flags & SR_RXNE:
                    self.flags |= SR_OVR
                else:
                    self._rdr = 0
                    self.flags |= SR_RXNE
            self._take(end)
        self._update_irq()

    def frame_end(self) -> int | None:
        """When the frame being shifted ends (TXE refills, BSY clears), or None."""
        return self._frame[3] if self._frame else None

    wake_ps = frame_end  # what a CPU polling SR waits for (latpanel.emu.machine's spin skip)

    def next_event(self) -> int | None:
        """The end of the frame being shifted, when an interrupt could follow from it. Without one
        enabled nothing outside sees the frame end until the CPU reads SR or DR, and advance()
        then catches up (the port polls TXE and BSY): no event, no stop for every byte."""
        if self._frame is None or not self.cr2 & (CR2_TXEIE | CR2_RXNEIE | CR2_ERRIE):
            return None
        return self._frame[3]

    def _update_irq(self) -> None:
        sr, cr2 = self._sr(), self.cr2
        self._irq.set((sr & SR_TXE and cr2 & CR2_TXEIE) or (sr & SR_RXNE and cr2 & CR2_RXNEIE)
                      or (sr & (SR_OVR | SR_MODF | SR_CRCERR) and cr2 & CR2_ERRIE))

    def read(self, offset: int, size: int) -> int:
        reg = offset & ~3
        if reg == 0x08:
            word = self._sr()
            if self._dr_read:
                self.flags &= ~SR_OVR
            self._dr_read = False
            self._modf_seen = bool(word & SR_MODF)
        elif reg == 0x0C:
            word = self._rdr
            self.flags &= ~SR_RXNE
            self._dr_read = True
        else:
            word = {0x00: self.cr1, 0x04: self.cr2, 0x10: self.crcpr, 0x1C: self.i2scfgr,
                    0x20: self.i2spr}.get(reg, 0)
        self._update_irq()
        return lane(word, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        now = self.machine.now_ps
        reg = offset & ~3
        if reg == 0x00:
            self.cr1 = merge_write(self.cr1, offset, size, value) & 0xFFFF
            if self._modf_seen:
                self.flags &= ~SR_MODF
                self._modf_seen = False
            if self.cr1 & CR1_MSTR and self.cr1 & CR1_SSM and not self.cr1 & CR1_SSI:
                self.flags |= SR_MODF
                self.cr1 &= ~(CR1_SPE | CR1_MSTR)
        elif reg == 0x04:
            self.cr2 = merge_write(self.cr2, offset, size, value) & 0xF7
        elif reg == 0x08:
            self.flags &= merge_write(self._sr(), offset, size, value) | ~SR_CRCERR  # rc_w0
        elif reg == 0x0C:
            self._txbuf = merge_write(0, offset, size, value) & (0xFFFF if self.cr1 & CR1_DFF else 0xFF)
        elif reg == 0x10:
            self.crcpr = merge_write(self.crcpr, offset, size, value) & 0xFFFF
        elif reg == 0x1C:
            self.i2scfgr = merge_write(self.i2scfgr, offset, size, value) & 0x0FBF
        elif reg == 0x20:
            self.i2spr = merge_write(self.i2spr, offset, size, value) & 0x03FF
        self._take(now)
        self._update_irq()
        self.machine.reschedule()
