"""USART1 at 0x40011000, IRQ 37, on APB2 (RM0090 Rev 21 section 30): the model is C
(latpanel/emu/native_usart.c, where its timing, transmit, receive and DMA semantics are described);
this is its facade (latpanel.emu.native), which is also the link's two ends:

- `offer(data)` puts the host's bytes on the RX line now; they arrive one frame apart. The C model
  queues up to native_usart.h's LP_USART_RX_RING bytes; the rest wait here and are pushed into it as
  room frees: at each call into the facade (`offer` among them), at `top_up()`, and when the ring
  runs dry with bytes still waiting here (the C model calls back, s.rx_low: what keeps the bytes
  coming during a long run with nothing else calling in). `backlog()`
  counts both; `rx_lost` the bytes that reached a disabled receiver.
- every frame sent goes to `tx_sink(byte, t_ps)` at its end: the C model buffers them and they are
  drained into tx_sink after every call into the facade, when the buffer is full (s.tx_full), and
  by `drain()` (chip.link_out() drains first).

Constructing it tells the C models the machine has a USART1 (lp_usart_connect): DMA2's USART1_RX
streams (native_dma.c) then take its bytes in C."""
from __future__ import annotations

import ctypes

from ..native import USART1, VOID_FN, NativePeripheral, native_of

TX_ENTRIES = 4096        # native_usart.h LP_USART_TX_ENTRIES
RX_RING = 65536          # native_usart.h LP_USART_RX_RING
COMPACT_BYTES = 1 << 20  # the overflow buffer drops the bytes it has pushed beyond this many

_U64, _U32, _P = ctypes.c_uint64, ctypes.c_uint32, ctypes.c_void_p


def _bind(lib) -> None:
    if getattr(lib, "_usart_ready", False):
        return
    for name, args, res in (("lp_usart_connect", [_P], None), ("lp_usart_offer", [_P, _U64], ctypes.c_int),
                            ("lp_usart_push", [_P, ctypes.c_char_p, _U32], _U32),
                            ("lp_usart_backlog", [_P], _U64), ("lp_usart_rx_lost", [_P], _U64),
                            ("lp_usart_rx_drops", [_P], _U64),
                            ("lp_usart_tx_drain", [_P, _P, _P, _U32], _U32)):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    lib._usart_ready = True


class Usart1(NativePeripheral):
    name = "USART1"
    base = 0x4001_1000
    size = 0x400
    model = USART1
    clock_gate = ("APB2", 4)
    irq_number = 37

    def __init__(self, machine, tx_sink=None) -> None:
        self.tx_sink = tx_sink
        self._overflow = bytearray()  # offered bytes the ring had no room for: _overflow[_pushed:]
        self._pushed = 0
        self._drops = 0               # the C model's rx_drops when the overflow was last in step
        self._tx_bytes = (ctypes.c_uint16 * TX_ENTRIES)()
        self._tx_times = (ctypes.c_uint64 * TX_ENTRIES)()
        _bind(native_of(machine).lib)
        super().__init__(machine)
        f = self.native.fields
        self._callbacks = (VOID_FN(lambda: self.native._guard(self.drain)),  # kept: ctypes frees it otherwise
                           VOID_FN(lambda: self.native._guard(self._push)))
        f.tx_full, f.rx_low = self._callbacks
        self.lib.lp_usart_connect(self.native.ptr)

    # ---- every call: the overflow in step with the C queue, the sent frames out

    def _call(self, fn, *args):
        try:
            return self.native.call(fn, *args)
        finally:
            self._after()

    def _after(self) -> None:
        self._in_step()
        self._push()
        self.drain()

    def _in_step(self) -> None:
        """The C model dropped its queue (a reset, the divider cleared while bytes were on their
        way: counted lost there): the bytes waiting here went with it."""
        drops = self.lib.lp_usart_rx_drops(self.native.ptr)
        if drops != self._drops:
            self._drops = drops
            self._overflow.clear()
            self._pushed = 0

    def _push(self) -> None:
        """Waiting bytes into the C ring, as many as it has room for."""
        self._in_step()
        waiting = len(self._overflow) - self._pushed
        if waiting <= 0:
            return
        chunk = bytes(self._overflow[self._pushed:self._pushed + min(waiting, RX_RING)])
        self._pushed += self.lib.lp_usart_push(self.native.ptr, chunk, len(chunk))
        if self._pushed == len(self._overflow):
            self._overflow.clear()
            self._pushed = 0
        elif self._pushed >= COMPACT_BYTES:
            del self._overflow[:self._pushed]
            self._pushed = 0

    def drain(self) -> None:
        """The frames sent so far into tx_sink, in order."""
        lib, ptr = self.lib, self.native.ptr
        while True:
            k = lib.lp_usart_tx_drain(ptr, self._tx_bytes, self._tx_times, TX_ENTRIES)
            if not k:
                return
            sink = self.tx_sink
            if sink is not None:
                data, times = self._tx_bytes, self._tx_times
                for i in range(k):
                    sink(data[i], times[i])

    def top_up(self) -> None:
        """Waiting bytes into the C ring and sent frames out now (not needed for correctness: the
        ring calls back when it runs dry)."""
        self._after()

    # ---- the link

    def offer(self, data: bytes) -> None:
        """Bytes the host put on the RX line, now (machine.now_ps)."""
        data = bytes(data)
        self._in_step()

        def offer(ptr, count: int) -> None:
            taken = self.lib.lp_usart_offer(ptr, count)
            self._in_step()  # a queue dropped in the advance to now is behind these bytes
            if taken:  # the receiver takes them: queued behind the rest
                self._overflow += data

        try:
            self.native.call(offer, len(data))
        finally:
            self._after()

    def backlog(self) -> int:
        """Bytes offered that have not arrived yet (paced at the baud rate)."""
        return self.lib.lp_usart_backlog(self.native.ptr)

    @property
    def rx_lost(self) -> int:
        """Bytes that reached a disabled receiver (since the last reset)."""
        return self.lib.lp_usart_rx_lost(self.native.ptr)
