"""The peripheral models written in C (native.h says which and why), as the machine and the tests
see them: `NativeModels`, the one lp_native of a machine (its shared fields in ctypes, the
callbacks into Python, the pin trace drained into machine.trace), and `NativePeripheral`, the base
of the register-level facades (stm32f4.Gpio, Tim2, Tim3, Spi1, Dma2, Usart1, OtgFs) with the bus.Peripheral
interface.

In the machine (latpanel.emu.machine) the CPU's accesses to these models go from Unicorn straight
into C (native_bus.c's MMIO callbacks); the facades there serve set-up and reset. On the tests'
fake machine, which has no CPU, every access goes through the facade: time and clocks are copied
from the fake machine before each call, and the trace is drained after it.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

from .bus import Peripheral

NEVER = 2 ** 64 - 1
GPIOA, GPIOB, GPIOC, TIM2, TIM3, SPI1, DMA2, IWDG, USART1, SCS, OTG_FS, MODELS = range(12)
TRACE_ENTRIES, TRACE_BITS, FAULT_BYTES = 4096, 1 << 20, 240
PIN, SHIFT = 0, 1
U64, U32 = ctypes.c_uint64, ctypes.c_uint32
IRQ_FN = ctypes.CFUNCTYPE(None, ctypes.c_int, ctypes.c_int)
VOID_FN = ctypes.CFUNCTYPE(None)
SOURCES = ("native_bus.c", "native_gpio.c", "native_tim.c", "native_spi.c", "native_dma.c", "native_scs.c",
           "native_cpu.c", "native_iwdg.c", "native_board.c", "native_usart.c", "native_otg_fs.c")


class TraceEntry(ctypes.Structure):
    _fields_ = [("t_ps", U64), ("ps_per_bit", U64), ("kind", U32), ("port", U32), ("pin", U32),
                ("level", U32), ("offset", U32), ("nbits", U32)]


class Shared(ctypes.Structure):
    """lp_native_shared (native.h)."""
    _fields_ = [("now_ps", U64), ("counted", U64), ("cycle_ps", U64), ("horizon_ps", U64),
                ("py_due_ps", U64), ("native_due_ps", U64), ("native_event_ps", U64),
                ("cycles", ctypes.c_void_p), ("limit", ctypes.c_void_p),
                ("apb1_timer_hz", U64), ("pclk2_hz", U64), ("hclk_hz", U64),
                ("sram", ctypes.c_void_p), ("sram_base", U64), ("sram_size", U64),
                ("flash", ctypes.c_void_p), ("flash_base", U64), ("flash_size", U64),
                ("irq", IRQ_FN), ("catch_up", VOID_FN), ("trace_full", VOID_FN), ("fault", VOID_FN),
                ("system_reset", VOID_FN), ("watchdog_reset", VOID_FN),
                ("tx_full", VOID_FN), ("rx_low", VOID_FN),
                ("trace_count", U64), ("trace_bits", U64), ("trace_lost", U64),
                ("trace", TraceEntry * TRACE_ENTRIES), ("bits", ctypes.c_uint8 * TRACE_BITS),
                ("fault_message", ctypes.c_char * FAULT_BYTES), ("accesses", U64)]


def library():
    """The emulator's C library (block_counter.c and the models, one build)."""
    from .counter import library as lpemu
    lib = lpemu()
    if getattr(lib, "_native_ready", False):
        return lib
    p = ctypes.c_void_p
    for name, args, res in (("lp_native_bytes", [], U64), ("lp_native_shared_bytes", [], U64),
                            ("lp_native_init", [p], None), ("lp_native_reset", [p, ctypes.c_int], None),
                            ("lp_native_read", [p, ctypes.c_int, U32, U32], U32),
                            ("lp_native_write", [p, ctypes.c_int, U32, U32, U32], None),
                            ("lp_native_advance_model", [p, ctypes.c_int, U64], None),
                            ("lp_native_next_change", [p, ctypes.c_int], U64),
                            ("lp_native_next_event", [p, ctypes.c_int], U64),
                            ("lp_native_deliver", [p, U64], None), ("lp_native_schedule", [p], None),
                            ("lp_native_mmio_context", [p, ctypes.c_int], ctypes.c_void_p),
                            ("lp_gpio_connect_timer", [p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                                       ctypes.c_int], None),
                            ("lp_gpio_drive", [p, ctypes.c_int, ctypes.c_int, ctypes.c_int], None),
                            ("lp_tim_channel_level", [p, ctypes.c_int, ctypes.c_int], ctypes.c_int),
                            ("lp_spi_frame_end", [p], U64),
                            ("lp_cpu_setup", [p, p, p, p, p, p, p, p, p], None), ("lp_cpu_attach", [p], None),
                            ("lp_cpu_reset", [p], None), ("lp_cpu_take_pending", [p], ctypes.c_int),
                            ("lp_cpu_wakes", [p], ctypes.c_int), ("lp_cpu_irq", [p, ctypes.c_int, ctypes.c_int], None),
                            ("lp_cpu_wfi_resume", [p], U64), ("lp_cpu_clear_wfi", [p], None),
                            ("lp_cpu_exceptions_taken", [p], U64),
                            ("lp_board_bytes", [], U64),
                            ("lp_board_init", [p, U32, U32, U32, p, p, p, p, p, p, p, U64, U32, U32, p], None),
                            ("lp_board_role", [p, ctypes.c_int, ctypes.c_int, ctypes.c_int], None),
                            ("lp_board_counts", [p, p], None), ("lp_board_settle", [p, U64], None),
                            ("lp_board_pin", [p, ctypes.c_int, ctypes.c_int, ctypes.c_int, U64], None),
                            ("lp_board_shift", [p, ctypes.c_char_p, U64, U64, U64], None),
                            ("lp_board_feed", [p, p], None),
                            ("lp_dma_rx_interrupts", [p, ctypes.c_int], ctypes.c_int)):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    if lib.lp_native_shared_bytes() != ctypes.sizeof(Shared):
        raise RuntimeError("native.h and latpanel.emu.native disagree on the shared fields' layout")
    lib._native_ready = True
    return lib


def sources() -> list[Path]:
    here = Path(__file__).resolve().parent
    return [here / name for name in SOURCES]


def time_or_none(t: int) -> int | None:
    return None if t == NEVER else t


class NativeModels:
    """One lp_native: the C models of a machine. `machine` is the machine (latpanel.emu.machine,
    which passes its counter's cycles and limit and its memory) or a fake one (the tests: no CPU,
    time and clocks taken from it before every call)."""

    def __init__(self, machine, *, cycles=None, limit=None, sram=None, flash=None) -> None:
        from .machine import FLASH_BASE, SRAM_BASE, Fault

        self._fault_type = Fault
        self.lib = library()
        self.machine = machine
        self._buffer = (ctypes.c_ubyte * self.lib.lp_native_bytes())()
        self.ptr = ctypes.addressof(self._buffer)
        self.lib.lp_native_init(self.ptr)
        self.fields = f = Shared.from_address(self.ptr)
        self.fake = cycles is None
        if sram is None:  # the fake machine's bytearrays
            sram = (ctypes.c_ubyte * len(machine.sram)).from_buffer(machine.sram)
            flash = (ctypes.c_ubyte * len(machine.flash)).from_buffer(machine.flash)
        self._memory = (sram, flash)
        f.sram, f.sram_base, f.sram_size = ctypes.addressof(sram), SRAM_BASE, ctypes.sizeof(sram)
        f.flash, f.flash_base, f.flash_size = ctypes.addressof(flash), FLASH_BASE, ctypes.sizeof(flash)
        if cycles is not None:
            f.cycles, f.limit = cycles, limit
        self._bits = memoryview(f.bits).cast("B")
        self.board = None  # the pin board fed from the trace buffer in C (attach_board)
        # kept here: ctypes frees a callback whose object is gone
        self._callbacks = (IRQ_FN(self._irq), VOID_FN(self._trace_full), VOID_FN(self._fault),
                           VOID_FN(self._system_reset), VOID_FN(self._watchdog))
        f.irq, f.trace_full, f.fault = self._callbacks[:3]
        f.watchdog_reset = self._callbacks[4]
        self.on_watchdog = None  # the IWDG facade's: the watchdog's timeout
        if not self.fake:
            f.system_reset = self._callbacks[3]
        self._error = None  # an exception raised in a callback from C, raised again after the call

    # ---- callbacks from C (an exception cannot cross C: kept, raised after the call)

    def _guard(self, fn, *args) -> None:
        try:
            fn(*args)
        except BaseException as exc:  # noqa: BLE001
            if self.fake:
                if self._error is None:
                    self._error = exc
            else:
                self.machine.callback_failed(exc)

    def _irq(self, number: int, level: int) -> None:
        self._guard(lambda: self.machine.irq(number).set(bool(level)))

    def _trace_full(self) -> None:
        self._guard(self.drain)

    def _fault(self) -> None:
        if not self.fake:  # the fake machine's call() raises it
            self._guard(self.machine.native_fault, self.take_fault())

    def _watchdog(self) -> None:
        if self.on_watchdog is not None:
            self._guard(self.on_watchdog)

    def _system_reset(self) -> None:  # SYSRESETREQ (AIRCR)
        self._guard(self.machine.system_reset, "software")

    def set_catch_up(self, fn):
        """The machine's catch-up (native.h); returns the callback object, which must be kept."""
        callback = VOID_FN(lambda: self._guard(fn))
        self.fields.catch_up = callback
        return callback

    def take_fault(self) -> str | None:
        """The fault a model reported, once."""
        f = self.fields
        if not f.fault_message:
            return None
        message = f.fault_message.decode(errors="replace")
        f.fault_message = b""
        return message

    # ---- calls into C

    def call(self, fn, *args):
        """fn(lp_native, *args) for a facade: on a fake machine with its time and clocks first and
        its trace drained after; a fault a model reported, or an exception in a callback, raised."""
        m, f = self.machine, self.fields
        if self.fake:
            f.now_ps = m.now_ps
            clocks = m.clocks
            if clocks is not None:
                f.apb1_timer_hz, f.pclk2_hz = clocks.apb1_timer_hz(), clocks.pclk2_hz()
        result = fn(self.ptr, *args)
        if self.fake:
            self.drain()
            fault = self.take_fault()
            if fault is not None:
                raise self._fault_type(fault)
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return result

    def attach_board(self, board) -> None:
        """The pin board (latpanel.emu.board.PinBoard) takes the buffered trace in C."""
        self.board = board

    def drain(self) -> None:
        """The buffered pin trace into the pin board, and into machine.trace's subscribers, in the
        order the models made it."""
        f = self.fields
        n = f.trace_count
        if not n:
            return
        trace, bits = self.machine.trace, self._bits
        if self.board is not None:
            try:
                self.board.feed(self)
            except BaseException:
                f.trace_count = f.trace_bits = 0
                raise
        f.trace_count = f.trace_bits = 0  # before the consumers run: a callback may not come back here
        if not trace.subscribed:
            return
        for i in range(n):
            e = f.trace[i]
            if e.kind == PIN:
                trace.pin("ABC"[e.port], e.pin, e.level, e.t_ps)
            else:
                trace.shift(bytes(bits[e.offset:e.offset + e.nbits]), e.t_ps, e.ps_per_bit)

    def next_event(self) -> int | None:
        return time_or_none(self.fields.native_event_ps)

    def next_change(self) -> int | None:
        return time_or_none(self.fields.native_due_ps)


def native_of(machine) -> NativeModels:
    """The machine's C models (a fake machine gets its own on first use)."""
    models = getattr(machine, "native", None)
    if models is None:
        models = machine.native = NativeModels(machine)
    return models


class NativePeripheral(Peripheral):
    """A register block modelled in C: `model` is its number in native.h."""

    model = -1

    def __init__(self, machine) -> None:
        self.native = native_of(machine)
        self.lib = self.native.lib
        super().__init__(machine)

    def _call(self, fn, *args):
        """Every register-level call goes through here (a facade with more to do after a call,
        USART1's, overrides it)."""
        return self.native.call(fn, *args)

    def reset(self) -> None:
        self._call(self.lib.lp_native_reset, self.model)

    def read(self, offset: int, size: int) -> int:
        return self._call(self.lib.lp_native_read, self.model, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        self._call(self.lib.lp_native_write, self.model, offset, size, value)

    def advance(self, now_ps: int) -> None:
        self._call(self.lib.lp_native_advance_model, self.model, now_ps)

    def next_event(self) -> int | None:
        return time_or_none(self.lib.lp_native_next_event(self.native.ptr, self.model))

    def next_change(self) -> int | None:
        return time_or_none(self.lib.lp_native_next_change(self.native.ptr, self.model))
