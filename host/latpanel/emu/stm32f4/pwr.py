"""PWR, the power controller, at 0x40007000 (RM0090 Rev 22 5.4, the STM32F405xx/07xx registers).

PWR_CR (5.4.1, reset 0x00004000: VOS = 1, scale 1) is stored; CWUF and CSBF read 0 and clear WUF
and SBF. PWR_CSR (5.4.2): VOSRDY reads 1, the regulator being at the selected scale (RM0090 gives
no settling time for the F405/407); BRR follows BRE at once. BRE and BRR belong to the backup
domain and survive a system reset (5.4.2 notes). Low-power modes, the PVD and wake-up are not
modelled (nothing sets WUF or SBF)."""
from __future__ import annotations

from ..bus import Peripheral, lane, merge_write

CR_RESET = 0x0000_4000
CR_WRITABLE = 0x0000_43F3   # LPDS, PDDS, PVDE, PLS, DBP, FPDS, VOS (CWUF/CSBF are write-1 actions)
CR_CWUF, CR_CSBF = 1 << 2, 1 << 3
CSR_WUF, CSR_SBF, CSR_BRR, CSR_EWUP, CSR_BRE, CSR_VOSRDY = 1, 2, 1 << 3, 1 << 8, 1 << 9, 1 << 14
CR_DBP = 1 << 8


class Pwr(Peripheral):
    name = "PWR"
    base = 0x4000_7000
    size = 0x400
    clock_gate = ("APB1", 28)

    def __init__(self, machine) -> None:
        self.bre = False  # backup domain (5.4.2: not reset by a system or power reset)
        super().__init__(machine)

    def reset(self) -> None:
        self.cr = CR_RESET
        self.flags = 0          # WUF, SBF
        self.ewup = False

    def _csr(self) -> int:
        bre = CSR_BRE | CSR_BRR if self.bre else 0
        return self.flags | bre | (CSR_EWUP if self.ewup else 0) | CSR_VOSRDY

    def read(self, offset: int, size: int) -> int:
        reg = offset & ~3
        return lane(self.cr if reg == 0 else self._csr() if reg == 4 else 0, offset, size)

    def write(self, offset: int, size: int, value: int) -> None:
        reg = offset & ~3
        if reg == 0:
            word = merge_write(self.cr, offset, size, value)
            self.cr = word & CR_WRITABLE
            if word & CR_CWUF:
                self.flags &= ~CSR_WUF
            if word & CR_CSBF:
                self.flags &= ~CSR_SBF
        elif reg == 4:
            word = merge_write(self._csr(), offset, size, value)
            self.ewup = bool(word & CSR_EWUP)
            if self.cr & CR_DBP:  # "The DBP bit of the PWR_CR register must be set before BRE can be written"
                self.bre = bool(word & CSR_BRE)
