"""USART1 at 0x40011000, IRQ 37 (RM0090 Rev 21 section 30; registers 30.6), on APB2.

Timing: a bit lasts 8 x (2 - OVER8) x USARTDIV PCLK2 cycles (30.3.4), which is BRR cycles with
OVER8 = 0 and 8 x mantissa + fraction[2:0] cycles with OVER8 = 1 (30.6.3); a frame is start bit,
8 or 9 data bits (M) and the STOP bits of CR2.

Transmit (30.3.2): with UE and TE, a DR write goes to the shift register at once when it is
empty (TXE set again), else when the shift register frees; each frame goes to `tx_sink(byte,
t_ps)` at its end (the end of the stop bit). TC is set when a data frame ends with TDR empty and
cleared by the next DR write. Setting TE sends an idle frame first ("Setting the TE bit drives the
USART to send an idle frame as first transmission").

Receive (30.3.3): `offer(data)` puts bytes on the RX line; with UE and RE they arrive one frame
apart, the first one frame after it was offered (or after the previous byte). A byte that arrives
while RXNE is set is lost and sets ORE; RXNE clears on a DR read, ORE (and NF, FE, PE) on a read of
SR followed by a read of DR (30.6.1). Bytes that reach a disabled receiver are lost (`rx_lost`).

DMA (30.3.13): with CR3.DMAR a received byte requests the DMA stream attached to USART1_RX
(`dma_rx`, set by the DMA2 model while such a stream runs), which reads DR at once: the byte goes
to the stream, RXNE is cleared again, so no overrun can occur while the stream keeps up.

The interrupt line (30.4, table 147) is TXE.TXEIE | TC.TCIE | (RXNE or ORE).RXNEIE | IDLE.IDLEIE |
PE.PEIE. Not modelled: parity, noise and framing errors (the line is clean), IDLE, LIN, smartcard,
IrDA, hardware flow control, transmit DMA (DMAT)."""
from __future__ import annotations

from collections import deque

from ..bus import Peripheral, lane, merge_write

SR_PE, SR_FE, SR_NF, SR_ORE, SR_IDLE, SR_RXNE, SR_TC, SR_TXE = (1 << b for b in range(8))
SR_RC_W0 = SR_RXNE | SR_TC | (1 << 8) | (1 << 9)  # RXNE, TC, LBD, CTS: cleared by writing 0
SR_ERRORS = SR_PE | SR_FE | SR_NF | SR_ORE | SR_IDLE
CR1_RE, CR1_TE, CR1_IDLEIE, CR1_RXNEIE, CR1_TCIE, CR1_TXEIE, CR1_PEIE = 4, 8, 16, 32, 64, 128, 256
CR1_M, CR1_UE, CR1_OVER8 = 1 << 12, 1 << 13, 1 << 15
CR3_DMAR = 1 << 6
STOP_HALF_BITS = (2, 1, 4, 3)  # CR2 STOP: 1, 0.5, 2, 1.5 stop bits
IDLE_FRAME = None              # what the shift register holds while it sends the idle frame


class Usart1(Peripheral):
    name = "USART1"
    base = 0x4001_1000
    size = 0x400
    clock_gate = ("APB2", 4)
    irq_number = 37

    traces_pins = False  # its changes are bytes (tx_sink, the DMA): no order with pin changes needed

    def __init__(self, machine, tx_sink=None) -> None:
        self.tx_sink = tx_sink
        self._irq = machine.irq(self.irq_number)
        # the DMA stream on USART1_RX: dma_rx(byte, t_ps) -> True once it took the byte; its
        # interrupts may come with any byte (dma_rx_interrupts())
        self.dma_rx = None
        self.dma_rx_interrupts = lambda: False
        super().__init__(machine)

    def reset(self) -> None:
        self.sr = SR_TXE | SR_TC  # 0x00C0
        self.brr = self.cr1 = self.cr2 = self.cr3 = self.gtpr = 0
        self._rdr = 0
        self._tdr = None
        self._shift = IDLE_FRAME
        self._shift_end = None      # end of the frame being sent, None: shift register empty
        self._rx: deque = deque()
        self._rx_next = None        # arrival time of self._rx[0]
        self._rx_line_free = 0      # end of the last frame on the RX line
        self._sr_seen = 0           # error flags an SR read saw (cleared by the next DR read)
        self.rx_lost = 0
        self._irq.set(False)

    # ---- timing ----

    def frame_ps(self) -> int | None:
        """One frame on the wire at the programmed baud rate, or None without a divider."""
        div = ((self.brr >> 4) << 3) | (self.brr & 7) if self.cr1 & CR1_OVER8 else self.brr & 0xFFFF
        if div == 0:
            return None
        half_bits = 2 * (1 + (9 if self.cr1 & CR1_M else 8)) + STOP_HALF_BITS[(self.cr2 >> 12) & 3]
        hz = self.machine.clocks.pclk2_hz()
        return -(-div * half_bits * 10 ** 12 // (2 * hz))

    def _on(self, bit: int) -> bool:
        return bool(self.cr1 & CR1_UE and self.cr1 & bit)

    def _tx_start(self, t: int, data) -> None:
        frame = self.frame_ps()
        if frame is not None:
            self._shift, self._shift_end = data, t + frame

    def _tx_take(self, t: int) -> None:
        """TDR into the shift register when it is free."""
        if self._shift_end is None and self._tdr is not None and self._on(CR1_TE) and self.frame_ps():
            data, self._tdr = self._tdr, None
            self.sr |= SR_TXE
            self._tx_start(t, data)

    def advance(self, now_ps: int) -> None:
        while self._shift_end is not None and self._shift_end <= now_ps:
            t, data = self._shift_end, self._shift
            self._shift_end = None
            if data is not IDLE_FRAME and self.tx_sink is not None:
                self.tx_sink(data, t)
            self._tx_take(t)
            if self._shift_end is None and self._tdr is None and data is not IDLE_FRAME:
                self.sr |= SR_TC
        while self._rx_next is not None and self._rx_next <= now_ps:
            t = self._rx_line_free = self._rx_next
            self._arrive(self._rx.popleft(), t)
            frame = self.frame_ps()
            self._rx_next = t + frame if self._rx and frame else None
            if self._rx_next is None:
                self.rx_lost += len(self._rx)
                self._rx.clear()
        self._update_irq()

    def next_change(self) -> int | None:
        times = [t for t in (self._shift_end, self._rx_next) if t is not None]
        return min(times) if times else None

    def next_event(self) -> int | None:
        """A frame that may raise an interrupt: a sent one with TXEIE or TCIE, a received one
        with RXNEIE or a DMA stream's interrupt enabled. A byte the DMA takes quietly, or one
        sent with no interrupt, is only a change (delivered before the CPU's next access)."""
        times = []
        if self._shift_end is not None and self.cr1 & (CR1_TXEIE | CR1_TCIE):
            times.append(self._shift_end)
        if self._rx_next is not None and (self.cr1 & CR1_RXNEIE or (self._dma_takes() and self.dma_rx_interrupts())):
            times.append(self._rx_next)
        return min(times) if times else None

    def _dma_takes(self) -> bool:
        return bool(self.cr3 & CR3_DMAR) and self.dma_rx is not None

    def dma_attached(self) -> None:
        """A stream on USART1_RX has started: a byte already waiting in RDR is a request too
        (DMAR asks while RXNE is set), answered at once."""
        if self._dma_takes() and self.sr & SR_RXNE and self.dma_rx(self._rdr, self.machine.now_ps):
            self.sr &= ~SR_RXNE
            self._update_irq()

    # ---- the link ----

    def offer(self, data: bytes) -> None:
        """Bytes the host put on the RX line, now (machine.now_ps)."""
        now = self.machine.now_ps
        self.advance(now)
        frame = self.frame_ps()
        if not self._on(CR1_RE) or frame is None:
            self.rx_lost += len(data)
            return
        self._rx.extend(data)
        if self._rx_next is None and self._rx:
            self._rx_next = max(now, self._rx_line_free) + frame
        self.machine.reschedule()

    def _arrive(self, byte: int, t: int) -> None:
        if not self._on(CR1_RE):
            self.rx_lost += 1
        elif self._dma_takes() and not self.sr & SR_RXNE and self.dma_rx(byte, t):
            self._rdr = byte  # RXNE set, and cleared by the DMA's read of DR at once
        elif self.sr & SR_RXNE:
            self.sr |= SR_ORE  # RDR keeps the previous byte, this one is lost (30.3.3)
        else:
            self._rdr = byte
            self.sr |= SR_RXNE

    def _update_irq(self) -> None:
        sr, cr1 = self.sr, self.cr1
        self._irq.set((sr & SR_TXE and cr1 & CR1_TXEIE) or (sr & SR_TC and cr1 & CR1_TCIE)
                      or (sr & (SR_RXNE | SR_ORE) and cr1 & CR1_RXNEIE)
                      or (sr & SR_IDLE and cr1 & CR1_IDLEIE) or (sr & SR_PE and cr1 & CR1_PEIE))

    # ---- registers ----

    def read(self, offset: int, size: int) -> int:
        reg = offset & ~3
        if reg == 0x00:
            self._sr_seen = self.sr & SR_ERRORS
            word = self.sr
        elif reg == 0x04:
            word = self._rdr
            self.sr &= ~(SR_RXNE | self._sr_seen)
            self._sr_seen = 0
            self._update_irq()
        else:
            word = {0x08: self.brr, 0x0C: self.cr1, 0x10: self.cr2, 0x14: self.cr3, 0x18: self.gtpr}.get(reg, 0)
        return lane(word, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        now = self.machine.now_ps
        reg = offset & ~3
        if reg == 0x00:
            word = merge_write(self.sr, offset, size, value)
            self.sr &= word | ~SR_RC_W0
        elif reg == 0x04:
            self._tdr = merge_write(0, offset, size, value) & 0x1FF
            self.sr &= ~(SR_TXE | SR_TC)
        elif reg == 0x08:
            self.brr = merge_write(self.brr, offset, size, value) & 0xFFFF
        elif reg == 0x0C:
            was_sending = self._on(CR1_TE)
            self.cr1 = merge_write(self.cr1, offset, size, value) & 0xBFFF
            if self._on(CR1_TE) and not was_sending and self._shift_end is None:
                self._tx_start(now, IDLE_FRAME)
        elif reg == 0x10:
            self.cr2 = merge_write(self.cr2, offset, size, value) & 0x7F7F
        elif reg == 0x14:
            self.cr3 = merge_write(self.cr3, offset, size, value) & 0x0FFF
        elif reg == 0x18:
            self.gtpr = merge_write(self.gtpr, offset, size, value) & 0xFFFF
        self._tx_take(now)
        self._update_irq()
        self.machine.reschedule()
