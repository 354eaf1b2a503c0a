"""The machine: a Cortex-M4 (Unicorn 2, Thumb-2) with the STM32F405/407 memory map, the core
peripherals Unicorn leaves out (NVIC, SCB, SysTick: latpanel.emu.core_peripherals), exception entry
and return as ARMv7-M specifies them (native_cpu.c), and emulated time. The models the CPU touches
every few microseconds (GPIO, TIM2/3, SPI1, DMA2, IWDG, the SCS) and exception entry and return are
C behind Unicorn's MMIO and hooks (latpanel.emu.native): a Python call per register access or
exception cost about 10-20 us of the host's time, which made the emulator far slower than the chip.
The machine keeps the run slices, the Python models (RCC, PWR, FLASH, USART1) and the hand-over
between the two.

Memory (RM0090 2.3, 2.4): 1 MB flash at 0x08000000, aliased at 0 (BOOT0 = 0: main flash at 0),
read-only to the CPU (a store into it is handed to the FLASH interface model, which programs it
when PG is set); SRAM1+SRAM2 128 KB at 0x20000000, CCM 64 KB at 0x10000000; system memory at
0x1FFF0000 with the unique ID and the flash size word; the peripheral buses at 0x40000000-0x5FFFFFFF
and the private peripheral bus at 0xE0000000 are memory-mapped I/O to the models.

Time: every translated block adds its estimated Cortex-M4 cycles times the cycle time of SYSCLK:
a block hook in C (block_counter.c, which states the model: the Cortex-M4 TRM's cycles per
instruction class decoded from the Thumb-2 encodings, P = 2 for a taken branch, FLASH_ACR's wait
states on a non-sequential fetch that misses the modelled ART cache) counts instructions and cycles,
in total and per active exception (0: thread mode; latpanel.emu.counter, latpanel.emu.profile).
The run's limit is a cycle count. Exception entry adds 12 cycles and return 10 (TRM 3.3.1's
interrupt latency), charged to the exception; a spin loop the machine skips is charged as the
cycles it would have taken. A run slice ends at the models' next event (one that may raise an
interrupt: a timer update, a received byte), where it is delivered; changes nothing but a pin or a
register shows (a compare on OE, the end of a DMA burst) do not stop the CPU: they are delivered
in time order before its next bus access after them and at the slice's end (bus.py). An interrupt
a model raises is taken at the next block boundary.

Exceptions (ARMv7-M Architecture Reference Manual B1.5): the pending exception of highest priority
whose group priority beats the current execution priority (active exceptions, PRIMASK, BASEPRI) is
entered by stacking r0-r3, r12, lr, the return address and xPSR on the current stack (8-byte
aligned, xPSR bit 9 recording the padding), LR = EXC_RETURN, IPSR = the exception number, PC = the
vector read through VTOR. Unicorn reports an EXC_RETURN branch as interrupt 8 at PC 0xFFFFFFF8;
native_cpu.c unstacks in that hook and the run goes on at the return address (Unicorn follows a
PC written in a hook), or stops to tail-chain when another exception is due.

Sleep (B1.5.19): a WFI stops Unicorn after it (the machine hooks every WFI in the code, as it
hooks the unmasking instructions, to know that it was one); the CPU then sleeps, emulated time
jumping from event to event with no instruction run and no cycle counted (sleep_ps says how much),
until an exception is pending whose priority would preempt the execution priority with PRIMASK
taken as 0 (a pending interrupt wakes a WFI even while PRIMASK masks it; it is taken once PRIMASK
is cleared). The
firmware uses no floating point (checked when it is loaded: CONTROL.FPCA never set), so frames
are always the basic 8 words.
"""
from __future__ import annotations

import ctypes
import struct

import numpy as np
from unicorn import (UC_ARCH_ARM, UC_HOOK_CODE, UC_HOOK_INTR, UC_HOOK_MEM_WRITE_PROT, UC_MODE_MCLASS,
                     UC_MODE_THUMB, UC_PROT_ALL, UC_PROT_EXEC, UC_PROT_READ, Uc, UcError)
from unicorn.arm_const import (UC_ARM_REG_BASEPRI, UC_ARM_REG_CONTROL, UC_ARM_REG_IPSR, UC_ARM_REG_LR,
                               UC_ARM_REG_MSP, UC_ARM_REG_PC, UC_ARM_REG_PRIMASK, UC_ARM_REG_PSP,
                               UC_ARM_REG_R0, UC_ARM_REG_R1, UC_ARM_REG_R2, UC_ARM_REG_R3, UC_ARM_REG_R12,
                               UC_ARM_REG_SP, UC_ARM_REG_XPSR, UC_CPU_ARM_CORTEX_M4)

from .bus import Irq, Peripheral
from .counter import BlockCounter
from .native import NativeModels, NativePeripheral
from .registers import RegisterBank
from .trace import Trace

FLASH_BASE = 0x08000000
FLASH_SIZE = 1024 * 1024
SRAM_BASE, SRAM_SIZE = 0x20000000, 128 * 1024
CCM_BASE, CCM_SIZE = 0x10000000, 64 * 1024
SYSMEM_BASE, SYSMEM_SIZE = 0x1FFF0000, 0x10000
PERIPH_BASE, PERIPH_SIZE = 0x40000000, 0x20000000
PPB_BASE, PPB_SIZE = 0xE0000000, 0x00100000
PS_PER_S = 10 ** 12
NEVER = 1 << 62  # no change due
NO_ADDRESS = 2 ** 64 - 1
# native_cpu.h's register order
CPU_REGS = (UC_ARM_REG_R0, UC_ARM_REG_R1, UC_ARM_REG_R2, UC_ARM_REG_R3, UC_ARM_REG_R12, UC_ARM_REG_LR, UC_ARM_REG_PC,
            UC_ARM_REG_XPSR, UC_ARM_REG_CONTROL, UC_ARM_REG_MSP, UC_ARM_REG_PSP, UC_ARM_REG_SP, UC_ARM_REG_IPSR,
            UC_ARM_REG_BASEPRI, UC_ARM_REG_PRIMASK)


class Fault(Exception):
    """The emulated firmware did what the machine does not model (an access to no memory, a fault):
    the message names the address and the PC."""


def _shared(name: str) -> property:
    """A field of the time the machine shares with the C models (native.h's lp_native_shared)."""
    return property(lambda self: getattr(self._shared, name), lambda self, value: setattr(self._shared, name, value))


class Machine:
    """The chip. `models` are the peripheral models (Peripheral subclasses) mapped at their base;
    `core` the core peripherals (NVIC, SCB, SysTick) as one model at 0xE000E000; the machine owns
    flash, RAM, the CPU and time. `clocks` is the RCC model (what sets SYSCLK). The models written
    in C (latpanel.emu.native) are `native`: the CPU's accesses to them go from Unicorn into C."""

    # time, kept where the C models see it
    now_ps = _shared("now_ps")
    _counted = _shared("counted")  # cycle count that now_ps includes
    _cycle_ps = _shared("cycle_ps")
    _horizon_ps = _shared("horizon_ps")  # the run ends here
    _due_ps = _shared("py_due_ps")  # at or before the earliest next_change() of the Python models

    def __init__(self) -> None:
        self.trace = Trace()
        self.flash = (ctypes.c_ubyte * FLASH_SIZE)()
        ctypes.memset(self.flash, 0xFF, FLASH_SIZE)
        self._flash_view = memoryview(self.flash).cast("B")
        self.sram = (ctypes.c_ubyte * SRAM_SIZE)()
        self.counter = BlockCounter(self.flash, FLASH_SIZE, self.sram, SRAM_SIZE)
        self._counter = self.counter.fields
        from .counter import CounterFields
        here = ctypes.addressof(self._counter)
        self.native = NativeModels(self, cycles=here + CounterFields.cycles.offset,
                                   limit=here + CounterFields.limit.offset, sram=self.sram, flash=self.flash)
        self._shared = self.native.fields
        self._catch_up_callback = self.native.set_catch_up(self._catch_up_from_c)
        self._native_models: list[NativePeripheral] = []
        self._io_mapped = False
        self.now_ps = 0
        self.uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)
        for base in (FLASH_BASE, 0):
            self.uc.mem_map_ptr(base, FLASH_SIZE, UC_PROT_READ | UC_PROT_EXEC, ctypes.addressof(self.flash))
        self.uc.mem_map_ptr(SRAM_BASE, SRAM_SIZE, UC_PROT_ALL, ctypes.addressof(self.sram))
        self.uc.mem_map(CCM_BASE, CCM_SIZE, UC_PROT_ALL & ~UC_PROT_EXEC)  # CCM: data only (RM0090 2.3.1)
        self.uc.mem_map(SYSMEM_BASE, SYSMEM_SIZE, UC_PROT_READ)
        self.models: list[Peripheral] = []  # the Python models
        # each model's next_event(), asked again only after something may have changed it: an
        # access to the model, its events being delivered, a reschedule() or a clock change
        self._next_at: dict[Peripheral, int | None] = {}
        self._change_at: dict[Peripheral, int | None] = {}  # and its next_change()
        self._due_ps = NEVER  # the Python models to bring up first
        self._stale: set[Peripheral] = set()
        self._writing: Peripheral | None = None  # the model whose register write is running
        self._by_page: dict[int, Peripheral] = {}
        self._irqs: dict[int, Irq] = {}
        self.clocks = None
        self.core = None           # core_peripherals.CorePeripherals, set by attach_core
        self.flash_if = None       # the FLASH interface model (programs stores into flash)
        self.on_reset = None       # on_reset(kind): the RCC's reset flags
        self.on_flash_change = None  # on_flash_change(offset, size): e.g. the flash file's write-through
        self._cycle_ps = PS_PER_S // 16_000_000
        self._horizon_ps = 0
        self._counted = 0
        self._reset_requested = False
        self._pending_stores: list = []
        self._cpu_fault: str | None = None
        # spin loops on a status register: the last read (address, value, instruction and cycle counts)
        self._last_read = (None, None, 0, 0)
        self._repeats = 0
        self.spin_skipped_ps = 0  # emulated time jumped over in spin loops
        self.delivered_ps = 0  # the models' events are delivered up to this time (an exception
        # entry moves now_ps on past it: what a pin consumer may settle to is this)
        self._unmask_at: set[int] = set()  # flash offsets of CPSIE i / MSR PRIMASK|BASEPRI
        self._wfi_at: set[int] = set()  # flash offsets of WFI
        self.sleeping = False
        self.sleep_ps = 0  # emulated time the CPU slept (WFI)
        self.counter.install(self.uc)
        self._pc = RegisterBank(self.uc, [UC_ARM_REG_PC])
        self._setup_cpu()
        self.uc.hook_add(UC_HOOK_MEM_WRITE_PROT, self._on_flash_store, begin=0, end=SYSMEM_BASE - 1)

    # ---- wiring

    def add(self, model: Peripheral) -> Peripheral:
        """Map a model at its base (its size in 1 KB pages; models never share a page). The
        peripheral space is mapped at the first reset or run: no model is added after that."""
        if self._io_mapped:
            raise RuntimeError(f"{model.name}: added after the peripheral space was mapped")
        for page in range(model.base >> 10, (model.base + model.size + 1023) >> 10):
            if page in self._by_page:
                raise ValueError(f"{model.name} overlaps {self._by_page[page].name}")
            self._by_page[page] = model
        if isinstance(model, NativePeripheral):
            self._native_models.append(model)  # its time is the C models' own (native_bus.c)
            return model
        self.models.append(model)
        self._stale.add(model)
        return model

    def _map_io(self) -> None:
        """The peripheral space and the private peripheral bus: each C model's pages to its
        callbacks in C, the rest (Python models, reserved space) to the machine's."""
        if self._io_mapped:
            return
        self._io_mapped = True
        from unicorn.unicorn_py3.unicorn import uclib

        lib = self.native.lib
        read_fn = ctypes.cast(lib.lp_mmio_read, ctypes.c_void_p)
        write_fn = ctypes.cast(lib.lp_mmio_write, ctypes.c_void_p)
        for base, size in ((PERIPH_BASE, PERIPH_SIZE), (PPB_BASE, PPB_SIZE)):
            at, end = base, base + size
            for model in sorted((m for m in self._native_models if base <= m.base < end), key=lambda m: m.base):
                if model.base > at:
                    self.uc.mmio_map(at, model.base - at, self._mmio_read, at, self._mmio_write, at)
                user = ctypes.c_void_p(lib.lp_native_mmio_context(self.native.ptr, model.model))
                status = uclib.uc_mmio_map(self.uc._uch, model.base, model.size, read_fn, user, write_fn, user)
                if status != 0:
                    raise RuntimeError(f"{model.name}: cannot map its registers (unicorn error {status})")
                at = model.base + model.size
            if at < end:
                self.uc.mmio_map(at, end - at, self._mmio_read, at, self._mmio_write, at)

    # ---- the C models' calls

    def _catch_up_from_c(self) -> None:
        """An access to a C model found a Python model's change or the run's end due: everyone's
        changes up to now first, as before any access."""
        self._deliver_events()

    def callback_failed(self, exc: BaseException) -> None:
        """A Python callback from C raised: the run stops with it."""
        if self._cpu_fault is None:
            self._cpu_fault = str(exc) if isinstance(exc, Fault) else f"{type(exc).__name__}: {exc}"
        self.stop_soon()
        self.uc.emu_stop()

    def native_fault(self, message: str) -> None:
        """A C model met what it does not model."""
        if self._cpu_fault is None:
            self._cpu_fault = message
        self.stop_soon()
        self.uc.emu_stop()

    def _clocks_to_native(self) -> None:
        c = self.clocks
        if c is not None:
            f = self._shared
            f.apb1_timer_hz, f.pclk2_hz, f.hclk_hz = c.apb1_timer_hz(), c.pclk2_hz(), c.hclk_hz()

    def attach_core(self, core) -> None:
        """The System Control Space model (core_peripherals.CorePeripherals, in C): exceptions
        can be pending from now on."""
        self.core = self.add(core)
        self.native.lib.lp_cpu_attach(self.native.ptr)

    def _setup_cpu(self) -> None:
        """Exception entry and return and the hooks on CPSIE/MSR and WFI, in C (native_cpu.c)."""
        from unicorn.unicorn_py3.unicorn import uclib

        lib, uc = self.native.lib, self.uc
        fn = lambda f: ctypes.cast(f, ctypes.c_void_p)  # noqa: E731
        ids = (ctypes.c_int * len(CPU_REGS))(*CPU_REGS)
        lib.lp_cpu_setup(self.native.ptr, ctypes.cast(uc._uch, ctypes.c_void_p), fn(uclib.uc_reg_read_batch),
                         fn(uclib.uc_reg_write_batch), fn(uclib.uc_mem_read), fn(uclib.uc_mem_write),
                         fn(uclib.uc_emu_stop), ctypes.c_void_p(ctypes.addressof(self._counter)), ids)
        self._add_c_hook(UC_HOOK_INTR, lib.lp_cpu_interrupt_hook, 1, 0)

    def _add_c_hook(self, kind: int, callback, begin: int, end: int) -> None:
        from unicorn.unicorn_py3.unicorn import uclib

        handle = ctypes.c_size_t()
        status = uclib.uc_hook_add(self.uc._uch, ctypes.byref(handle), kind, ctypes.cast(callback, ctypes.c_void_p),
                                   ctypes.c_void_p(self.native.ptr), begin, end)
        if status != 0:
            raise RuntimeError(f"cannot install a hook (unicorn error {status})")

    @property
    def exceptions_taken(self) -> int:
        return self.native.lib.lp_cpu_exceptions_taken(self.native.ptr)

    def irq(self, number: int) -> Irq:
        """The interrupt line IRQ `number` (exception 16 + number)."""
        if number not in self._irqs:
            self._irqs[number] = Irq(number, self._irq_changed)
        return self._irqs[number]

    def _irq_changed(self, number: int, level: bool) -> None:
        if self.core is not None:
            self.native.lib.lp_cpu_irq(self.native.ptr, number, int(level))  # and stops the run when it rises
        elif level:
            self.stop_soon()

    # ---- what models may ask (bus.MachineView)

    def reschedule(self) -> None:
        """The caller's next event may have moved: asked again, and the run ends early only if it
        now comes before the current slice's end. From inside a register write, the write's own
        check does that for the written model."""
        if self._writing is not None:
            self._stale.add(self._writing)
            return
        self._stale.update(self.models)
        t = self.next_event_ps()
        if t is not None and t < self._horizon_ps:
            self._horizon_ps = t
            self._set_limit()

    def _ask(self, model: Peripheral) -> tuple[int | None, int | None]:
        """The model's next event and next change, kept (it is no longer stale)."""
        self._stale.discard(model)
        t = self._next_at[model] = model.next_event()
        c = self._change_at[model] = model.next_change()
        return t, c

    def _ask_now(self, model: Peripheral) -> None:
        """Asked again in the middle of a run: a change or an event it now has sooner than the
        others' moves the delivery or the run's end forward."""
        t, c = self._ask(model)
        if c is not None and c < self._due_ps:
            self._due_ps = c
        if t is not None and t < self._horizon_ps:
            self._horizon_ps = t
            self._set_limit()

    def stop_soon(self) -> None:
        """End the current run slice at the next block boundary (an interrupt may be due)."""
        self._horizon_ps = self.now_ps
        self._counter.limit = 0

    def flash_bytes(self):
        return self._flash_view

    def flash_changed(self, offset: int, size: int) -> None:
        """Code translated from the changed flash is stale: drop it (both mappings)."""
        for base in (FLASH_BASE, 0):
            self.uc.ctl_remove_cache(base + offset, base + offset + size)
        self.counter.code_changed()
        self._scan_code(offset, size)
        if self.on_flash_change is not None:
            self.on_flash_change(offset, size)

    def _scan_code(self, offset: int, size: int) -> None:
        """Instructions the machine must see run, found in the changed flash and hooked (a data
        word that happens to look like one only costs a needless hook):
        - A pending exception that PRIMASK or BASEPRI holds back must be taken right after the
          instruction that lowers them, which changes no memory the machine would see: every CPSIE
          i (0xB662) and MSR PRIMASK/BASEPRI/BASEPRI_MAX, Rn (0xF38n 0x881x; ARMv7-M B5.2.3) stops
          the run after it, before the next instruction.
        - WFI (0xBF30, and 0xF3AF 0x8003; A7.7.171) stops Unicorn after it without saying why: the
          hook notes where the WFI would resume, so that run_slice knows the CPU went to sleep."""
        lo, hi = max(0, (offset & ~1) - 4), min(FLASH_SIZE, (offset + size + 5) & ~1)  # halfwords
        hw = np.frombuffer(self._flash_view[lo:hi], dtype="<u2")
        cps = np.flatnonzero(hw == 0xB662)
        msr = np.flatnonzero(((hw[:-1] & 0xFFF0) == 0xF380) & (hw[1:] >= 0x8810) & (hw[1:] <= 0x8812))
        wfi = np.flatnonzero(hw == 0xBF30)
        wfi_w = np.flatnonzero((hw[:-1] == 0xF3AF) & (hw[1:] == 0x8003))
        # the hook runs before the instruction at its address: hook the one after the unmasking one
        for at in [lo + 2 * int(i) + 2 for i in cps] + [lo + 2 * int(i) + 4 for i in msr]:
            if at not in self._unmask_at:
                self._unmask_at.add(at)
                for base in (FLASH_BASE, 0):
                    self._add_c_hook(UC_HOOK_CODE, self.native.lib.lp_cpu_unmask_hook, base + at, base + at)
        for at in [lo + 2 * int(i) for i in wfi] + [lo + 2 * int(i) for i in wfi_w]:
            if at not in self._wfi_at:
                self._wfi_at.add(at)
                for base in (FLASH_BASE, 0):
                    self._add_c_hook(UC_HOOK_CODE, self.native.lib.lp_cpu_wfi_hook, base + at, base + at)

    def system_reset(self, kind: str | None = None) -> None:
        """A reset at the end of this step; `kind` ("software": SYSRESETREQ) goes to on_reset, the
        RCC's reset flags (a model that notes its own, the IWDG, passes none)."""
        if kind is not None and self.on_reset is not None:
            self.on_reset(kind)
        self._reset_requested = True
        self.stop_soon()

    # ---- memory helpers

    def load_flash(self, offset: int, data: bytes) -> None:
        ctypes.memmove(ctypes.addressof(self.flash) + offset, data, len(data))
        self.flash_changed(offset, len(data))

    def map_sysmem(self, address: int, data: bytes) -> None:
        self.uc.mem_write(address, data)

    def read_memory(self, address: int, size: int) -> bytes:
        """What a bus master other than the CPU (a DMA stream, exception entry) reads: from the
        SRAM array directly, elsewhere through Unicorn."""
        if SRAM_BASE <= address and address + size <= SRAM_BASE + SRAM_SIZE:
            return bytes(memoryview(self.sram)[address - SRAM_BASE:address - SRAM_BASE + size])
        return bytes(self.uc.mem_read(address, size))

    def write_memory(self, address: int, data: bytes) -> None:
        """What a bus master other than the CPU (a DMA stream, exception entry) writes: into the
        SRAM array directly (code run from SRAM is never a target here, a DMA's or a stack frame:
        translated code is not dropped), elsewhere through Unicorn."""
        if SRAM_BASE <= address and address + len(data) <= SRAM_BASE + SRAM_SIZE:
            ctypes.memmove(ctypes.addressof(self.sram) + address - SRAM_BASE, data, len(data))
        else:
            self.uc.mem_write(address, data)

    def read32(self, address: int) -> int:
        offset = address - FLASH_BASE if address >= FLASH_BASE else address
        if 0 <= offset <= FLASH_SIZE - 4:  # flash and its alias: the array itself (vectors)
            return struct.unpack_from("<I", self.flash, offset)[0]
        return struct.unpack("<I", self.uc.mem_read(address, 4))[0]

    def pc(self) -> int:
        return self._pc.read()[0]

    # ---- time

    def set_sysclk(self, hz: int) -> None:
        self._cycle_ps = max(1, PS_PER_S // hz)

    def cycles_to_ps(self, cycles: int) -> int:
        return cycles * self._cycle_ps

    @property
    def instructions(self) -> int:
        return self._counter.instructions

    @property
    def cycles(self) -> int:
        return self._counter.cycles

    def _sync(self) -> None:
        """now_ps up to the cycles counted so far (at the current SYSCLK)."""
        n = self._counter.cycles
        self.now_ps += (n - self._counted) * self._cycle_ps
        self._counted = n

    def _set_limit(self) -> None:
        """Stop the run once emulated time reaches the horizon."""
        ahead = self._horizon_ps - self.now_ps
        self._counter.limit = self._counted + (max(0, ahead) + self._cycle_ps - 1) // self._cycle_ps

    # ---- memory-mapped I/O

    def _model_at(self, address: int) -> Peripheral | None:
        return self._by_page.get(address >> 10)

    def _catch_up_events(self) -> None:
        """Before an access: the changes due before it (a timer's compare on a pin, the end of a
        DMA burst, or an event in the block that ran past the slice's end) happen first, so the
        pin trace stays in time order."""
        now = self.now_ps
        if now >= self._due_ps or now >= self._horizon_ps or now >= self._shared.native_due_ps:
            self._deliver_events()

    def _mmio_read(self, uc, offset: int, size: int, base: int) -> int:
        self._sync()
        self._catch_up_events()
        address = base + offset
        model = self._model_at(address)
        if model is None:
            return 0  # reserved space reads as zero here (silicon: a bus fault for most of it)
        model.advance(self.now_ps)
        self._stale.add(model)  # a read may clear flags and so move an event
        value = model.read(address - model.base, size) & ((1 << (8 * size)) - 1)
        self._spin_check(model, address, value)
        return value

    SPIN_INSTRUCTIONS = 16  # at most this many instructions between two reads of a spin loop

    def _spin_check(self, model: Peripheral, address: int, value: int) -> None:
        """A tight loop reading one register that keeps its value (a wait for TXE, BSY, a ready
        flag) would only burn emulated cycles until the model changes it: after the third such
        read, time jumps to that change (model.wake_ps(), else its next event), or to the end of
        the slice when an event elsewhere comes first. The loop keeps the CPU busy meanwhile: the
        jump is counted as the cycles it spans, and as the instructions the loop runs in them
        (spin_skipped_ps says how much time that was)."""
        n, cycles = self._counter.instructions, self._counter.cycles
        last_address, last_value, last_n, last_cycles = self._last_read
        self._last_read = (address, value, n, cycles)
        if address != last_address or value != last_value or n - last_n > self.SPIN_INSTRUCTIONS:
            self._repeats = 0
            return
        self._repeats += 1
        if self._repeats < 2:
            return
        wake = model.wake_ps() if hasattr(model, "wake_ps") else model.next_change()
        if wake is None or wake <= self.now_ps:
            return
        target = min(wake, self._horizon_ps)
        if target > self.now_ps:
            skipped = -(-(target - self.now_ps) // self._cycle_ps)
            self.counter.add(skipped)
            if cycles > last_cycles:
                self.counter.add_instructions(skipped * (n - last_n) // (cycles - last_cycles))
            self.spin_skipped_ps += skipped * self._cycle_ps
            self._sync()
            self._last_read = (address, value, self._counter.instructions, self._counter.cycles)
            self._set_limit()

    def _mmio_write(self, uc, offset: int, size: int, value: int, base: int) -> None:
        self._sync()
        self._catch_up_events()
        self._last_read = (None, None, 0, 0)
        address = base + offset
        model = self._model_at(address)
        if model is None:
            return
        model.advance(self.now_ps)
        self._writing = model
        try:
            model.write(address - model.base, size, value & ((1 << (8 * size)) - 1))
        finally:
            self._writing = None
        if model is self.core:
            self._stale.add(model)
            self.stop_soon()  # enables, pends, priorities: an exception may be due at once
            return
        if model is self.flash_if and (self.flash_if.busy_until_ps() or 0) > self.now_ps:
            self._stale.add(model)
            self.stop_soon()  # an erase started: the next fetch from flash stalls (run_slice)
            return
        if self.clocks is not None and model is self.clocks:
            self.set_sysclk(self.clocks.sysclk_hz())  # a clock switch: the next instructions' time
            self._clocks_to_native()
            self._stale.update(self.models)  # and every clocked model's next event
            self._due_ps = 0
            self._set_limit()
        if model is self.flash_if:
            self.counter.flash_timing(model.acr)  # wait states, prefetch, cache of the next fetches
        self._ask_now(model)  # the write may have scheduled something sooner than this slice's end

    def _on_flash_store(self, uc, access, address: int, size: int, value: int, _user) -> bool:
        """A store into the flash (or its alias). Unicorn completes the instruction (with its
        address writeback) and writes the value into the buffer; the run stops at the next block
        boundary (stopping inside the store would make Unicorn execute it again), and the machine
        puts the old bytes back and hands each store to the FLASH interface, which programs it or
        refuses it as the chip would (run_slice)."""
        self._sync()
        if address >= FLASH_SIZE and not FLASH_BASE <= address < FLASH_BASE + FLASH_SIZE:
            self._cpu_fault = f"store to read-only memory at 0x{address:08x}"
            return False
        offset = address & (FLASH_SIZE - 1)
        self._pending_stores.append((offset, size, value & ((1 << (8 * size)) - 1),
                                     bytes(self._flash_view[offset:offset + size])))
        self.stop_soon()
        return True

    # ---- exceptions

    def take_pending(self) -> bool:
        """Enter the pending exception that may preempt now, if any (native_cpu.c)."""
        if not self.native.lib.lp_cpu_take_pending(self.native.ptr):
            if self._cpu_fault:  # the entry failed (an FPU frame, a stack outside memory)
                fault, self._cpu_fault = self._cpu_fault, None
                raise Fault(fault)
            return False
        self.sleeping = False  # an exception taken ends a WFI; it returns to the instruction after it
        return True

    # ---- reset and running

    def reset(self) -> None:
        """A system reset (power-on or SYSRESETREQ/IWDG): every model to its reset state, the CPU
        from the vector table at 0 (MSP from word 0, PC from word 1); RAM keeps its contents."""
        self._map_io()
        for model in self.models:
            model.reset()
        self._stale.update(self.models)
        if self.clocks is not None:
            self.set_sysclk(self.clocks.sysclk_hz())  # the reset clock (HSI)
            self._clocks_to_native()
        for model in self._native_models:
            model.reset()
        self.native.lib.lp_cpu_reset(self.native.ptr)
        self.counter.reset()
        if self.flash_if is not None:
            self.counter.flash_timing(self.flash_if.acr)
        self._reset_requested = False
        self._pending_stores = []
        self.sleeping = False
        uc = self.uc
        uc.reg_write(UC_ARM_REG_PRIMASK, 0)
        uc.reg_write(UC_ARM_REG_BASEPRI, 0)
        uc.reg_write(UC_ARM_REG_CONTROL, 0)
        uc.reg_write(UC_ARM_REG_IPSR, 0)
        msp = self.read32(0)
        uc.reg_write(UC_ARM_REG_MSP, msp)
        uc.reg_write(UC_ARM_REG_SP, msp)
        uc.reg_write(UC_ARM_REG_LR, 0xFFFFFFFF)
        uc.reg_write(UC_ARM_REG_PC, self.read32(4) | 1)

    def next_event_ps(self) -> int | None:
        """The earliest next_event() of the models (and, kept in _due_ps, the earliest change).
        Models are asked again only when stale: after an access, a delivery, a reschedule, a
        clock change. A read is taken not to bring a model's changes forward (it clears flags)."""
        if self._stale:
            for model in list(self._stale):
                self._ask(model)
            self._due_ps = self._earliest_change()
        times = [t for t in self._next_at.values() if t is not None]
        native = self.native.next_event()
        if native is not None:
            times.append(native)
        return min(times) if times else None

    def _earliest_change(self) -> int:
        changes = [c for c in self._change_at.values() if c is not None]
        return min(changes) if changes else NEVER

    def _deliver_events(self) -> None:
        """Every model's changes up to now, in time order across the models (one model's change
        before another's later one): the model with the earliest change is brought to it, asked
        again, and so on; the C models' changes before a Python model's go in one call (native_bus.c
        orders them among themselves)."""
        self.next_event_ps()
        now = self.now_ps
        shared, lib = self._shared, self.native.lib
        while True:
            due = self._due_ps
            if shared.native_due_ps <= min(now, due):  # the C models' changes before the next Python one
                upto = min(now, due)
                lib.lp_native_deliver(self.native.ptr, upto)
                if shared.native_due_ps <= upto:
                    raise Fault(self.native.take_fault() or "a C model's change was not delivered")
                continue
            if due > now:
                break
            changes = [(m, c) for m, c in self._change_at.items() if c is not None]
            if not changes:  # asked to look again (a clock change), and nothing is due
                self._due_ps = NEVER
                continue
            model, t = min(changes, key=lambda mc: mc[1])
            model.advance(t)
            _, c = self._ask(model)
            # a model brought to its change has it behind it: one still due then is a model's bug
            assert c is None or c > t, f"{model.name}: next_change() {c} after advance({t})"
            if model is self.clocks:  # an oscillator became ready: the clock tree may differ
                self._clocks_to_native()
                self._stale.update(self.models)
                self.next_event_ps()
            self._due_ps = self._earliest_change()
        self.native.drain()
        self.delivered_ps = now  # every model's events up to here are out (pins included)

    def run_until(self, t_end_ps: int) -> None:
        """Run the firmware until emulated time t_end_ps."""
        while self.now_ps < t_end_ps:
            self.run_slice(t_end_ps)

    def run_slice(self, t_limit_ps: int) -> None:
        """One stretch of execution up to the next event or t_limit_ps, then the events due, a
        reset if one was asked for, and the exception that is due."""
        self._map_io()
        lib = self.native.lib
        if self.clocks is not None:
            self.set_sysclk(self.clocks.sysclk_hz())  # SWS may have followed SW by itself
            self._clocks_to_native()
        nxt = self.next_event_ps()
        self._horizon_ps = min(t_limit_ps, nxt) if nxt is not None else t_limit_ps
        if self._horizon_ps > self.now_ps and not self._stalled() and not self._asleep():
            self._set_limit()
            pc = self.pc()
            lib.lp_cpu_clear_wfi(self.native.ptr)
            try:
                self.uc.emu_start(pc | 1, 0xFFFFFFFF)
                self.counter.run_ended()
                self._sync()
            except UcError as exc:
                self._sync()
                raise Fault(f"{self._cpu_fault or exc} (pc 0x{self.uc.reg_read(UC_ARM_REG_PC):08x})") from None
            wfi_resume = lib.lp_cpu_wfi_resume(self.native.ptr)
            if wfi_resume != NO_ADDRESS and (self.pc() | 1) == (wfi_resume | 1):
                self.sleeping = True
            if self._pending_stores:
                self._finish_flash_stores()
        if self._cpu_fault:
            fault, self._cpu_fault = self._cpu_fault, None
            raise Fault(fault)
        self._deliver_events()
        if self._reset_requested:
            self.reset()
            return
        while self.take_pending():
            pass

    @staticmethod
    def _in_flash(pc: int) -> bool:
        return pc < FLASH_SIZE or FLASH_BASE <= pc < FLASH_BASE + FLASH_SIZE

    def _stalled(self) -> bool:
        """The CPU waits for the flash (RM0090 3.5: a fetch from flash during an erase or a
        program stalls): time jumps to the end of the operation."""
        if self.flash_if is None:
            return False
        until = self.flash_if.busy_until_ps()
        if until is None or until <= self.now_ps:
            return False
        if self._in_flash(self.pc()):
            self.now_ps = min(until, self._horizon_ps) if self._horizon_ps > self.now_ps else until
            return True
        return False

    def _asleep(self) -> bool:
        """After a WFI: asleep until an exception wakes it, time jumping to the slice's end (the
        next event), where run_slice delivers what is due and asks again."""
        if not self.sleeping:
            return False
        if self.core is not None and self.native.lib.lp_cpu_wakes(self.native.ptr):
            self.sleeping = False
            return False
        self.sleep_ps += self._horizon_ps - self.now_ps
        self.now_ps = self._horizon_ps
        return True

    def _finish_flash_stores(self) -> None:
        stores, self._pending_stores = self._pending_stores, []
        for offset, size, _, old in reversed(stores):  # the oldest bytes last: what was there before
            self._flash_view[offset:offset + size] = old
            self.flash_changed(offset, size)
        if self.flash_if is None:
            return
        self._stale.add(self.flash_if)
        for offset, size, value, _ in stores:
            self.flash_if.advance(self.now_ps)
            self.flash_if.program(offset, size, value)
        # the code that stored runs from flash: it stalls until the programming is over (RM0090
        # 3.5), so the time is the operation's end before any next instruction, with nothing else
        # to run in between but events due before it (delivered in order by the slices that come)
        until = self.flash_if.busy_until_ps()
        nxt = self.next_event_ps()
        if until is not None and (nxt is None or nxt >= until) and self._in_flash(self.pc()):
            self.now_ps = max(self.now_ps, until)
            self.flash_if.advance(self.now_ps)
