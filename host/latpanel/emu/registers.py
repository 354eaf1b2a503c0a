"""CPU registers read and written in one call into libunicorn: uc_reg_read_batch and
uc_reg_write_batch on buffers made once. Why: the Python binding's reg_read builds its ctypes
arguments anew on every call (about 6 us each here), and exception entry and return touch a dozen
registers tens of thousands of times per emulated second."""
from __future__ import annotations

import ctypes

from unicorn.unicorn_py3.unicorn import uclib


class RegisterBank:
    """A fixed list of registers of one Uc. Every Cortex-M register Unicorn has is 32 bits wide;
    each gets an 8-byte slot (zeroed, little-endian), so a 32-bit write leaves no stale upper half."""

    def __init__(self, uc, registers) -> None:
        self._uch = uc._uch
        n = self._n = len(registers)
        self._ids = (ctypes.c_int32 * n)(*registers)
        self._values = (ctypes.c_uint64 * n)()
        base = ctypes.addressof(self._values)
        self._pointers = (ctypes.c_void_p * n)(*(base + 8 * i for i in range(n)))

    def read(self) -> list[int]:
        status = uclib.uc_reg_read_batch(self._uch, self._ids, self._pointers, self._n)
        if status:
            raise RuntimeError(f"uc_reg_read_batch failed (unicorn error {status})")
        return [v & 0xFFFFFFFF for v in self._values]

    def write(self, values) -> None:
        for i, v in enumerate(values):
            self._values[i] = v & 0xFFFFFFFF
        status = uclib.uc_reg_write_batch(self._uch, self._ids, self._pointers, self._n)
        if status:
            raise RuntimeError(f"uc_reg_write_batch failed (unicorn error {status})")
