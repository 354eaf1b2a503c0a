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
MSTR cleared; MODF clears on an SR read followed by a CR1 write).

DMA (28.3.9): with TXDMAEN the transmit buffer requests a byte whenever TXE is set, and a DMA2
stream (dma.py) answers at once. So when a stream starts, the whole burst is known: byte 0 is
written at the start, byte 1 when byte 0 moves into the shift register, byte k when byte k - 1 does
(k >= 2), and the bytes leave MOSI back to back. `dma_start` returns that schedule; SR's TXE and BSY
are read off it, and the burst goes to trace.shift as one transfer when its last bit is out (t0 its
first bit, ps_per_bit rounded down, so no modelled edge comes after the true one). The time between
a request and the DMA's write (a few AHB cycles, 10.3.5) is taken as zero: the byte time the TX
buffer gives it hides it. Not modelled: slave mode, receive-only and bidirectional receive, CRC,
TI frame format, I2S, RX DMA, a CPU write into DR during a DMA burst (a Fault)."""
from __future__ import annotations

from bisect import bisect_right

import numpy as np

from ..bus import Peripheral, lane, merge_write
from ..machine import Fault

CR1_MSTR, CR1_SPE, CR1_LSBFIRST, CR1_SSI, CR1_SSM = 1 << 2, 1 << 6, 1 << 7, 1 << 8, 1 << 9
CR1_RXONLY, CR1_DFF, CR1_BIDIOE, CR1_BIDIMODE = 1 << 10, 1 << 11, 1 << 14, 1 << 15
CR2_TXDMAEN, CR2_ERRIE, CR2_RXNEIE, CR2_TXEIE = 1 << 1, 1 << 5, 1 << 6, 1 << 7
SR_RXNE, SR_TXE, SR_CRCERR, SR_MODF, SR_OVR, SR_BSY = 1, 2, 1 << 4, 1 << 5, 1 << 6, 1 << 7
PS_PER_S = 10 ** 12


class DmaBurst:
    """A DMA stream's bytes through the TX buffer: `ends[k]` when byte k has left the shift register."""

    def __init__(self, data: bytes, requested: int, start: int, ends: list[int], ps_per_bit: int) -> None:
        self.data, self.requested, self.start, self.ends, self.ps_per_bit = data, requested, start, ends, ps_per_bit

    def written_at(self, k: int) -> int:
        """When the DMA writes byte k into DR."""
        return self.requested if k == 0 else self.start if k == 1 else self.ends[k - 2]

    def written(self, t: int) -> int:
        """Bytes written into DR by time t."""
        n = len(self.data)
        if t < self.start or n == 1:
            return 1
        return min(n, 2 + bisect_right(self.ends, t, 0, n - 2))

    def tx_empty_from(self) -> int:
        """The last byte has moved into the shift register (TXE for good)."""
        return self.start if len(self.data) == 1 else self.ends[-2]

    def truncate(self, n: int) -> None:
        self.data, self.ends = self.data[:n], self.ends[:n]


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
        self._dma: DmaBurst | None = None
        self._irq.set(False)

    def _sr(self) -> int:
        txe, bsy = self._txbuf is None, self._frame is not None
        d = self._dma
        if d is not None:
            now = self.machine.now_ps
            txe = txe and not (d.requested <= now < d.tx_empty_from())
            bsy = bsy or d.start <= now < d.ends[-1]
        return self.flags | (SR_TXE if txe else 0) | (SR_BSY if bsy else 0)

    # ---- DMA (dma.py calls these)
    def dma_start(self, data: bytes, now: int) -> DmaBurst:
        if not self.cr2 & CR2_TXDMAEN or not self._running():
            raise Fault("SPI1: a DMA stream started while SPI1 asks for no transmit DMA (TXDMAEN, SPE, "
                        "MSTR): a stream waiting for requests is not modelled")
        if self._txbuf is not None or self._dma is not None:
            raise Fault("SPI1: a DMA burst into a full TX buffer is not modelled")
        hz = self.machine.clocks.pclk2_hz()
        cycles_per_byte = (16 if self.cr1 & CR1_DFF else 8) * (2 << ((self.cr1 >> 3) & 7))
        start = self._frame[3] if self._frame is not None else now
        ends = [start + -(-(k + 1) * cycles_per_byte * PS_PER_S // hz) for k in range(len(data))]
        per_bit = cycles_per_byte * PS_PER_S // (hz * (16 if self.cr1 & CR1_DFF else 8))
        self._dma = DmaBurst(bytes(data), now, start, ends, per_bit)
        self.machine.reschedule(self)
        return self._dma

    def dma_truncate(self, n: int) -> None:
        if self._dma is not None:
            self._dma.truncate(n)
            self.machine.reschedule(self)

    def _dma_finish(self) -> None:
        d, self._dma = self._dma, None
        bits = np.unpackbits(np.frombuffer(d.data, dtype=np.uint8),
                             bitorder="little" if self.cr1 & CR1_LSBFIRST else "big")
        self.machine.trace.shift(bits.tobytes(), d.start, d.ps_per_bit)
        if not self.cr1 & (CR1_BIDIMODE | CR1_RXONLY):  # full duplex: a byte came in per byte out
            self.flags |= SR_OVR if (self.flags & SR_RXNE or len(d.data) > 1) else 0
            self.flags |= SR_RXNE
            self._rdr = 0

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
        if self._dma is not None and self._dma.ends[-1] <= now_ps:
            self._dma_finish()
        self._update_irq()

    def frame_end(self) -> int | None:
        """When the frame being shifted ends (TXE refills, BSY clears), or None."""
        if self._dma is not None:
            return self._dma.ends[-1] if self._frame is None else self._frame[3]
        return self._frame[3] if self._frame else None

    def wake_ps(self) -> int | None:
        """The next change of TXE or BSY, what a CPU polling SR waits for (the machine's spin skip)."""
        d, now = self._dma, self.machine.now_ps
        if d is not None and self._frame is None:
            return d.tx_empty_from() if now < d.tx_empty_from() else d.ends[-1]
        return self.frame_end()

    def next_event(self) -> int | None:
        """The end of the frame being shifted, when an interrupt could follow from it. Without one
        enabled nothing outside sees the frame end until the CPU reads SR or DR, and advance()
        then catches up (the port polls TXE and BSY): no event, no stop for every byte."""
        if self.cr2 & (CR2_TXEIE | CR2_RXNEIE | CR2_ERRIE):
            return self.next_change()
        return None

    def next_change(self) -> int | None:
        """The end of the frame being shifted or of the DMA burst: the bits reach the pin trace
        then (the machine delivers it before any later pin change)."""
        times = []
        if self._frame is not None:
            times.append(self._frame[3])
        if self._dma is not None:
            times.append(self._dma.ends[-1])
        return min(times) if times else None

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
            if self._dma is not None:
                raise Fault("SPI1: a CPU write into DR during a DMA burst is not modelled")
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
