"""The Python side of the machine's clock (block_counter.c, where the cycle model is described): the
counter structure as ctypes sees it, the library, and what the machine asks of it. Counts are
exact integers and deterministic: the same program and the same inputs give the same counts."""
from __future__ import annotations

import ctypes
from pathlib import Path

EXCEPTIONS = 128      # LP_EXCEPTIONS: counters per exception number, 0 = thread mode
PROBES = 4            # LP_PROBES: functions measured at once
PROBE_DEPTH = 8       # LP_PROBE_DEPTH: nested calls of one function measured
NO_ADDRESS = 2 ** 64 - 1
FLAG_ICEN, FLAG_PRFTEN = 1, 2
ACR_LATENCY, ACR_PRFTEN, ACR_ICEN, ACR_ICRST = 0xF, 1 << 8, 1 << 9, 1 << 11  # RM0090 3.9.1
U64 = ctypes.c_uint64


class OpenCall(ctypes.Structure):
    _fields_ = [("ret", U64), ("sp", U64), ("exception", U64), ("instructions", U64), ("cycles", U64)]


class Probe(ctypes.Structure):
    _fields_ = [("entry", U64), ("depth", U64), ("missed", U64), ("calls", U64), ("instructions", U64),
                ("cycles", U64), ("last_instructions", U64), ("last_cycles", U64), ("max_cycles", U64),
                ("open", OpenCall * PROBE_DEPTH)]


class CounterFields(ctypes.Structure):
    _fields_ = [("instructions", U64), ("cycles", U64), ("limit", U64),
                ("flash", ctypes.c_void_p), ("flash_size", U64), ("sram", ctypes.c_void_p), ("sram_size", U64),
                ("emu_stop", ctypes.c_void_p), ("reg_read", ctypes.c_void_p), ("uc", ctypes.c_void_p),
                ("sp_reg", ctypes.c_int64), ("lr_reg", ctypes.c_int64), ("pc_reg", ctypes.c_int64), ("blocks", U64),
                ("exception", U64), ("wait_states", U64), ("flash_flags", U64), ("expect", U64),
                ("block_address", U64), ("block_size", U64), ("stopped", U64),
                ("credit_address", U64), ("credit_exception", U64), ("credit_instructions", U64),
                ("credit_cycles", U64), ("generation", U64), ("decoded", ctypes.c_void_p),
                ("art_used", U64), ("art_recent", U64), ("art", ctypes.c_uint32 * 64),
                ("exception_instructions", U64 * EXCEPTIONS), ("exception_cycles", U64 * EXCEPTIONS),
                ("probes", Probe * PROBES)]


_library = None  # loaded once per process


def library():
    from ..cbuild import shared_library
    from ..resources import installed

    from .native import sources

    global _library
    if _library is not None:
        return _library
    here = Path(__file__).resolve().parent
    lib = ctypes.CDLL(str(shared_library("lpemu", [here / "block_counter.c", *sources()], [here], {},
                                         what="the emulator's C part (block counter, peripheral models)",
                                         strict=not installed())))
    lib.lp_counter_bytes.restype = U64
    lib.lp_decode_table_bytes.restype = U64
    lib.lp_counter_measure.argtypes = [ctypes.c_void_p, U64, ctypes.c_uint32, ctypes.POINTER(U64)]
    lib.lp_counter_measure.restype = U64
    if lib.lp_counter_bytes() != ctypes.sizeof(CounterFields):
        raise RuntimeError("block_counter.c and latpanel.emu.counter disagree on the counter's layout")
    _library = lib
    return lib


class BlockCounter:
    """The counter of one machine: its fields (`fields`, the ctypes structure the hook updates), and
    the calls the machine makes when it moves the PC, resets, changes code or flash timing."""

    def __init__(self, flash, flash_size: int, sram, sram_size: int) -> None:
        self.lib = library()
        self._decoded = (ctypes.c_ubyte * self.lib.lp_decode_table_bytes())()  # owned here, used by C
        self.fields = CounterFields(flash=ctypes.addressof(flash), flash_size=flash_size,
                                    sram=ctypes.addressof(sram), sram_size=sram_size,
                                    decoded=ctypes.addressof(self._decoded), expect=NO_ADDRESS,
                                    credit_address=NO_ADDRESS, art_recent=NO_ADDRESS)
        self._ref = ctypes.byref(self.fields)

    def install(self, uc) -> None:
        from unicorn import UC_HOOK_BLOCK
        from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_PC, UC_ARM_REG_SP
        from unicorn.unicorn_py3.unicorn import uclib

        f = self.fields
        f.emu_stop = ctypes.cast(uclib.uc_emu_stop, ctypes.c_void_p).value
        f.reg_read = ctypes.cast(uclib.uc_reg_read, ctypes.c_void_p).value
        f.uc = ctypes.cast(uc._uch, ctypes.c_void_p).value
        f.sp_reg, f.lr_reg, f.pc_reg = UC_ARM_REG_SP, UC_ARM_REG_LR, UC_ARM_REG_PC
        handle = ctypes.c_size_t()
        status = uclib.uc_hook_add(uc._uch, ctypes.byref(handle), UC_HOOK_BLOCK,
                                   ctypes.cast(self.lib.lp_block_hook, ctypes.c_void_p),
                                   ctypes.cast(ctypes.pointer(f), ctypes.c_void_p), 1, 0)
        if status != 0:
            raise RuntimeError(f"cannot install the block counter (unicorn error {status})")

    def add(self, cycles: int, exception: int | None = None) -> None:
        """Cycles the machine spends itself (exception entry and return, a spin loop it skipped),
        charged to `exception` (default: the active one)."""
        f = self.fields
        x = min(f.exception if exception is None else exception, EXCEPTIONS - 1)
        f.cycles += cycles
        f.exception_cycles[x] += cycles

    def add_instructions(self, n: int) -> None:
        f = self.fields
        f.instructions += n
        f.exception_instructions[min(f.exception, EXCEPTIONS - 1)] += n

    def enter(self, exception: int) -> None:
        """The machine moved the PC to an exception (or back from one: the exception now active)."""
        self.fields.exception = exception
        self.lib.lp_counter_jumped(self._ref)

    def run_ended(self) -> None:
        """After every emu_start: a block the machine stopped inside is counted once (the C side)."""
        self.lib.lp_counter_run_ended(self._ref)

    def reset(self) -> None:
        self.lib.lp_counter_reset(self._ref)

    def code_changed(self) -> None:
        self.lib.lp_counter_code_changed(self._ref)

    def flash_timing(self, acr: int) -> None:
        """FLASH_ACR as the FLASH interface holds it: wait states, prefetch, instruction cache (a
        write of ICRST empties the modelled cache)."""
        f = self.fields
        f.wait_states = acr & ACR_LATENCY
        f.flash_flags = (FLAG_ICEN if acr & ACR_ICEN else 0) | (FLAG_PRFTEN if acr & ACR_PRFTEN else 0)
        if acr & ACR_ICRST:
            f.art_used, f.art_recent = 0, NO_ADDRESS

    def measure(self, address: int, size: int) -> tuple[int, int]:
        """(instructions, cycles) of the code at address as one block, without wait states or
        branch penalty."""
        n = U64()
        cycles = self.lib.lp_counter_measure(self._ref, address, size, ctypes.byref(n))
        return n.value, cycles
