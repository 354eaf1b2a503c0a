"""DMA2 at 0x40026400 (RM0090 Rev 21 section 10; registers 10.5): the streams that feed SPI1's
transmit buffer, stream 3 or 5 on channel 3, memory to peripheral; and the streams that empty
USART1's receive buffer, stream 2 or 5 on channel 4, peripheral to memory (table 43, DMA2 request
mapping).

Registers: LISR/HISR the flags of streams 0-3 / 4-7 (FEIF, DMEIF, TEIF, HTIF, TCIF at bit 0, 6, 16,
22 of the word plus 0, 2, 3, 4, 5), LIFCR/HIFCR write 1 to clear them (10.5.1-10.5.4); per stream
at 0x10 + 0x18 * x: SxCR, SxNDTR, SxPAR, SxM0AR, SxM1AR, SxFCR (10.5.5-10.5.10). Setting EN starts
the transfer of NDTR items; the hardware clears EN at its end (TCIF set, 10.3.17 "end of
transfer"), HTIF once half the items have gone (10.3.11). EN cleared by software during a transfer
stops it after the item in flight, and TCIF is set then too (10.3.17). An access to memory the DMA
cannot reach (the CCM, 2.3.1: only the CPU's D-bus sees it) is a bus error: TEIF, EN cleared.

When the requests come is SPI1's business: the DMA writes a byte into SPI1_DR whenever TXE is set
(28.3.9), so the SPI model (spi.py) computes the whole burst's schedule when the stream starts and
this model reads NDTR and the flags off that schedule. The bytes are read from memory when the
stream starts (the firmware does not change a buffer while it is on its way out).

USART1_RX: every byte USART1 receives with DMAR set is a request, answered at once (usart.py): the
byte is written at M0AR + (items - NDTR) and NDTR counts down; HTIF when half the items have
come, TCIF after the last, when circular mode (10.3.9) reloads NDTR and starts again at M0AR, and
otherwise EN clears. The byte is in memory from the instant it arrives (the machine delivers the
arrivals before the CPU's next bus access, so a CPU that reads NDTR finds the bytes it counts).
Not modelled (a stream set up for anything else stops the emulation with a Fault naming it):
memory-to-memory transfers, other peripherals' requests, circular mode for SPI1_TX and
double-buffer mode, half-word and word items, bursts, the FIFO's thresholds (FIFO mode moves the
bytes at the same rate here), priorities between streams (the two kinds use different streams
and never wait for each other here), DMA1."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write
from ..machine import Fault

CR_EN, CR_DMEIE, CR_TEIE, CR_HTIE, CR_TCIE = 1, 1 << 1, 1 << 2, 1 << 3, 1 << 4
CR_PFCTRL, CR_CIRC, CR_PINC, CR_MINC, CR_DBM = 1 << 5, 1 << 8, 1 << 9, 1 << 10, 1 << 18
FEIF, DMEIF, TEIF, HTIF, TCIF = 1, 1 << 2, 1 << 3, 1 << 4, 1 << 5
FLAG_SHIFT = (0, 6, 16, 22)  # stream x % 4's flags in LISR/HISR (10.5.1)
IRQ_OF_STREAM = (56, 57, 58, 59, 60, 68, 69, 70)  # RM0090 table 61
SPI1_TX_STREAMS = {3: 3, 5: 3}  # stream: channel (table 43)
USART1_RX_STREAMS = {2: 4, 5: 4}
SPI1_DR = 0x4001_300C
USART1_DR = 0x4001_1004
SRAM = (0x2000_0000, 0x2002_0000)  # what a peripheral-to-memory stream may write
REACHABLE = ((0x2000_0000, 0x2002_0000), (0x0800_0000, 0x0810_0000))  # SRAM1+2, flash


class Stream:
    def __init__(self, index: int, irq) -> None:
        self.index = index
        self.irq = irq
        self.reset()

    def reset(self) -> None:
        self.cr = self.ndtr = self.par = self.m0ar = self.m1ar = 0
        self.fcr = 0x21  # FS = 100 (FIFO empty), FTH = 01 (10.5.10)
        self.flags = 0
        self.items = 0           # NDTR at the start of the running transfer
        self.schedule = None     # SPI1's burst: written(t), when the k-th item is written
        self.half_at = self.end_at = None
        self.receiving = False   # a USART1_RX stream is running

    def running(self) -> bool:
        """An SPI1_TX burst is on its way (a USART1_RX stream runs on the USART's requests)."""
        return self.schedule is not None


class Dma2(Peripheral):
    name = "DMA2"
    base = 0x4002_6400
    size = 0x400
    clock_gate = ("AHB1", 22)

    def __init__(self, machine, spi, usart=None) -> None:
        self.spi = spi
        self.usart = usart
        self.streams = [Stream(x, machine.irq(IRQ_OF_STREAM[x])) for x in range(8)]
        super().__init__(machine)

    def reset(self) -> None:
        for s in self.streams:
            s.reset()
            s.irq.set(False)
        self._detach_usart()

    # ---- time
    def advance(self, now_ps: int) -> None:
        for s in self.streams:
            if s.running():
                self._catch_up(s, now_ps)

    def _catch_up(self, s: Stream, now: int) -> None:
        if s.half_at is not None and now >= s.half_at:
            s.flags |= HTIF
            s.half_at = None
        if now >= s.end_at:
            s.flags |= TCIF
            s.cr &= ~CR_EN
            s.ndtr = 0
            s.schedule = None
        self._update_irq(s)

    def next_event(self) -> int | None:
        times = []
        for s in self.streams:
            if s.running():
                if s.half_at is not None and s.cr & CR_HTIE:
                    times.append(s.half_at)
                if s.cr & CR_TCIE:
                    times.append(s.end_at)
        return min(times) if times else None

    def wake_ps(self) -> int | None:
        """The next flag or EN change, what a CPU polling the stream waits for (the spin skip)."""
        times = [t for s in self.streams if s.running() for t in (s.half_at, s.end_at) if t is not None]
        return min(times) if times else None

    @staticmethod
    def _update_irq(s: Stream) -> None:
        enabled = (TCIF if s.cr & CR_TCIE else 0) | (HTIF if s.cr & CR_HTIE else 0) | \
                  (TEIF if s.cr & CR_TEIE else 0) | (DMEIF if s.cr & CR_DMEIE else 0)
        s.irq.set(s.flags & enabled or (s.flags & FEIF and s.fcr & 0x80))

    # ---- starting and stopping
    def _start(self, s: Stream) -> None:
        now = self.machine.now_ps
        c = s.cr
        what = f"DMA2 stream {s.index}"
        if USART1_RX_STREAMS.get(s.index) == (c >> 25) & 7 and s.par == USART1_DR and self.usart is not None:
            self._start_receiving(s)
            return
        if SPI1_TX_STREAMS.get(s.index) != (c >> 25) & 7 or s.par != SPI1_DR:
            raise Fault(f"{what}: only SPI1_TX (stream 3 or 5, channel 3, PAR = SPI1_DR) and USART1_RX "
                        "(stream 2 or 5, channel 4, PAR = USART1_DR) are modelled")
        if (c >> 6) & 3 != 1 or c & (CR_CIRC | CR_DBM | CR_PINC | CR_PFCTRL) or not c & CR_MINC:
            raise Fault(f"{what}: only memory-to-peripheral, incrementing memory, no circular or double "
                        "buffer mode is modelled")
        if (c >> 11) & 3 or (c >> 13) & 3 or (c >> 21) & 0xF:
            raise Fault(f"{what}: only byte items without bursts are modelled")
        if s.ndtr == 0:
            s.cr &= ~CR_EN  # nothing to move
            return
        if not any(lo <= s.m0ar and s.m0ar + s.ndtr <= hi for lo, hi in REACHABLE):
            s.flags |= TEIF
            s.cr &= ~CR_EN
            self._update_irq(s)
            return
        data = self.machine.read_memory(s.m0ar, s.ndtr)
        s.items = s.ndtr
        s.schedule = self.spi.dma_start(data, now)
        n = s.items
        s.end_at = s.schedule.written_at(n - 1)
        s.half_at = s.schedule.written_at((n + 1) // 2 - 1) if n >= 2 else None
        self._catch_up(s, now)

    # ---- USART1_RX

    def _start_receiving(self, s: Stream) -> None:
        c = s.cr
        what = f"DMA2 stream {s.index} (USART1_RX)"
        if (c >> 6) & 3 != 0 or c & (CR_DBM | CR_PINC | CR_PFCTRL) or not c & CR_MINC:
            raise Fault(f"{what}: only peripheral-to-memory, incrementing memory, no double buffer is modelled")
        if (c >> 11) & 3 or (c >> 13) & 3 or (c >> 21) & 0xF:
            raise Fault(f"{what}: only byte items without bursts are modelled")
        if s.ndtr == 0:
            s.cr &= ~CR_EN
            return
        if not (SRAM[0] <= s.m0ar and s.m0ar + s.ndtr <= SRAM[1]):
            s.flags |= TEIF  # the CCM or flash: a bus error (2.3.1)
            s.cr &= ~CR_EN
            self._update_irq(s)
            return
        s.items = s.ndtr
        s.receiving = True
        self.usart.dma_rx = lambda byte, t, s=s: self._receive(s, byte)
        self.usart.dma_rx_interrupts = lambda s=s: bool(s.cr & (CR_TCIE | CR_HTIE | CR_TEIE))
        self.usart.dma_attached()
        self.machine.reschedule(self.usart)

    def _receive(self, s: Stream, byte: int) -> bool:
        self.machine.write_memory(s.m0ar + s.items - s.ndtr, bytes((byte,)))
        s.ndtr -= 1
        if s.items - s.ndtr == s.items // 2 and s.items >= 2:
            s.flags |= HTIF
        if s.ndtr == 0:
            s.flags |= TCIF
            if s.cr & CR_CIRC:
                s.ndtr = s.items  # 10.3.9: reloaded, on from M0AR
            else:
                s.cr &= ~CR_EN
                s.receiving = False
                self._detach_usart()
        self._update_irq(s)
        return True

    def _detach_usart(self) -> None:
        if self.usart is not None:
            self.usart.dma_rx = None
            self.usart.dma_rx_interrupts = lambda: False

    def _stop(self, s: Stream) -> None:
        """EN cleared by software: the items written so far go out, the rest stay in NDTR."""
        if s.receiving:  # what has come stays in memory, NDTR says how much is left
            s.receiving = False
            self._detach_usart()
            s.flags |= TCIF
            self._update_irq(s)
            return
        now = self.machine.now_ps
        written = s.schedule.written(now)
        self.spi.dma_truncate(written)
        s.ndtr = s.items - written
        s.schedule = None
        s.flags |= TCIF
        self._update_irq(s)

    # ---- registers
    def _ndtr(self, s: Stream) -> int:
        if s.running():
            return s.items - s.schedule.written(self.machine.now_ps)
        return s.ndtr

    def read(self, offset: int, size: int) -> int:
        reg = offset & ~3
        if reg < 0x10:
            word = 0
            if reg in (0x00, 0x04):
                for k in range(4):
                    word |= self.streams[k + (4 if reg else 0)].flags << FLAG_SHIFT[k]
            return lane(word, offset, size)
        x, r = divmod(reg - 0x10, 0x18)
        if x >= 8:
            return 0
        s = self.streams[x]
        word = (s.cr, self._ndtr(s), s.par, s.m0ar, s.m1ar, s.fcr)[r // 4]
        return lane(word, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        reg = offset & ~3
        if reg < 0x10:
            if reg in (0x08, 0x0C):
                word = merge_write(0, offset, size, value)
                for k in range(4):
                    s = self.streams[k + (4 if reg == 0x0C else 0)]
                    s.flags &= ~((word >> FLAG_SHIFT[k]) & 0x3D)
                    self._update_irq(s)
            return
        x, r = divmod(reg - 0x10, 0x18)
        if x >= 8:
            return
        s = self.streams[x]
        if r == 0:
            was = s.cr & CR_EN
            new = merge_write(s.cr, offset, size, value) & 0x0FEF_FFFF
            if was:  # 10.5.5: only EN and the interrupt enables change while the stream runs
                keep = CR_DMEIE | CR_TEIE | CR_HTIE | CR_TCIE | CR_EN
                s.cr = (s.cr & ~keep) | (new & keep)
                if not s.cr & CR_EN:
                    self._stop(s)
            else:
                s.cr = new
                if s.cr & CR_EN:
                    self._start(s)
            self._update_irq(s)
        elif not s.cr & CR_EN:  # 10.5.6-10.5.9: the others are write-protected while EN is set
            if r == 4:
                s.ndtr = merge_write(s.ndtr, offset, size, value) & 0xFFFF
            elif r == 8:
                s.par = merge_write(s.par, offset, size, value)
            elif r == 12:
                s.m0ar = merge_write(s.m0ar, offset, size, value)
            elif r == 16:
                s.m1ar = merge_write(s.m1ar, offset, size, value)
            elif r == 20:
                s.fcr = (s.fcr & 0x38) | (merge_write(s.fcr, offset, size, value) & 0x87)
        self.machine.reschedule()
