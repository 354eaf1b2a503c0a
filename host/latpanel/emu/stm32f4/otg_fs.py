"""OTG_FS, the USB on-the-go full-speed core, at 0x50000000 (AHB2), IRQ 67 (RM0090 Rev 19 chapter
34), in device mode: the model is C (latpanel/emu/native_otg_fs.c, where what it does and what it
leaves out are written down); this is its facade (latpanel.emu.native) and the bus's host side, one
call per transaction, each answered with the handshake the core gives (ACK, NAK, STALL, NONE: no
handshake, as firmware/ports/host/lp_usb_host.h has them). latpanel.emu.usb drives it as a host
controller does.

What the C model cannot see is checked here, when the host starts a reset: the core's clock
(RCC_AHB2ENR.OTGFSEN, and 48 MHz from the main PLL's Q output: RM0090 7.2, "the USB OTG FS requires
a 48 MHz clock") and the pins (PA11/PA12 in alternate function 10). A board that gets one of them
wrong does not attach (`attach_problem()` says why)."""
from __future__ import annotations

import ctypes

from ..native import OTG_FS, NativePeripheral, native_of

ACK, NAK, STALL, NONE, DROPPED = 0, 1, -1, -2, 2
COUNTERS = ("naks", "stalls", "setups", "out_packets", "in_packets", "toggle_mismatches", "rx_underflows")

_U64, _U32, _P, _I = ctypes.c_uint64, ctypes.c_uint32, ctypes.c_void_p, ctypes.c_int


def _bind(lib) -> None:
    if getattr(lib, "_otg_ready", False):
        return
    for name, args, res in (("lp_otg_connect", [_P], None), ("lp_otg_attached", [_P], _I),
                            ("lp_otg_bus_reset", [_P, _I], None),
                            ("lp_otg_setup", [_P, _U32, ctypes.c_char_p], _I),
                            ("lp_otg_out", [_P, _U32, _U32, _I, ctypes.c_char_p, _U32], _I),
                            ("lp_otg_in", [_P, _U32, _U32, _P, _U32, ctypes.POINTER(_U32), ctypes.POINTER(_I)], _I),
                            ("lp_otg_address", [_P], _U32), ("lp_otg_generation", [_P], _U64),
                            ("lp_otg_counter", [_P, _I], _U64)):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    lib._otg_ready = True


class OtgFs(NativePeripheral):
    name = "OTG_FS"
    base = 0x5000_0000
    size = 0x4_0000  # registers, the 16 DFIFO windows, the direct FIFO RAM access (RM0090 34.16.1)
    model = OTG_FS
    clock_gate = ("AHB2", 7)
    irq_number = 67

    def __init__(self, machine, gpio_a=None) -> None:
        self.gpio_a = gpio_a  # the GPIOA facade, for the pins' alternate function
        _bind(native_of(machine).lib)
        super().__init__(machine)
        self.lib.lp_otg_connect(self.native.ptr)
        self._buf = (ctypes.c_uint8 * 64)()
        self._len, self._pid = _U32(), _I()

    # ---- what the C model cannot see

    def attach_problem(self) -> str | None:
        """Why the device is not on the bus (None: its pull-up is on and its clock and pins are right)."""
        rcc = self.machine.clocks
        if rcc is not None and hasattr(rcc, "regs"):
            if not rcc.enabled("AHB2", 7):
                return "the OTG_FS clock is off (RCC_AHB2ENR.OTGFSEN)"
            hz = pll48_hz(rcc)
            if hz != 48_000_000:
                return f"the OTG_FS clock is {hz} Hz, not 48 MHz (RCC_PLLCFGR PLLQ, or the PLL is off)"
        if self.gpio_a is not None:
            moder, afrh = self.gpio_a.read(0x00, 4), self.gpio_a.read(0x24, 4)
            for pin in (11, 12):
                if (moder >> 2 * pin) & 3 != 2 or (afrh >> 4 * (pin - 8)) & 0xF != 10:
                    return f"PA{pin} is not in alternate function 10 (OTG_FS_{'DM' if pin == 11 else 'DP'})"
        if not self._call(self.lib.lp_otg_attached):
            return ("the core's DP pull-up is off (GCCFG.PWRDWN, DCTL.SDIS, device mode, PCGCCTL, "
                    "or VBUS sensing on: the board has no VBUS on PA9)")
        return None

    # ---- the host's transactions

    def bus_reset(self, ended: bool) -> None:
        self._call(self.lib.lp_otg_bus_reset, int(ended))

    def setup(self, address: int, data: bytes) -> int:
        assert len(data) == 8
        return self._call(self.lib.lp_otg_setup, address, bytes(data))

    def out(self, address: int, ep: int, data: bytes, pid: int = -1) -> int:
        data = bytes(data)
        return self._call(self.lib.lp_otg_out, address, ep & 0x0F, pid, data, len(data))

    def in_(self, address: int, ep: int, cap: int = 64) -> tuple[int, bytes, int]:
        """(handshake, data, data PID) of one IN transaction."""
        r = self._call(self.lib.lp_otg_in, address, ep & 0x0F, self._buf, min(cap, 64),
                       ctypes.byref(self._len), ctypes.byref(self._pid))
        return r, bytes(self._buf[:self._len.value]) if r == ACK else b"", self._pid.value

    @property
    def address(self) -> int:
        """The address the device answers on."""
        return self.lib.lp_otg_address(self.native.ptr)

    @property
    def generation(self) -> int:
        """Counts the model's resets (a system reset takes the device off the bus)."""
        return self.lib.lp_otg_generation(self.native.ptr)

    def rx_words(self) -> int:
        """Words waiting in the RxFIFO (the firmware has not read them yet)."""
        return self.lib.lp_otg_counter(self.native.ptr, 7)

    def counters(self) -> dict[str, int]:
        return {name: self.lib.lp_otg_counter(self.native.ptr, k) for k, name in enumerate(COUNTERS)}


def pll48_hz(rcc) -> int:
    """The main PLL's Q output (RM0090 7.3.2: VCO = input / M x N, PLL48CK = VCO / Q), 0 while the
    PLL is not locked or Q is one of the invalid codes 0 and 1."""
    if not rcc._ready("PLL"):
        return 0
    cfg = rcc.regs[0x04]
    m, n, q = cfg & 0x3F, (cfg >> 6) & 0x1FF, (cfg >> 24) & 0xF
    source = (rcc.hse_hz or 0) if rcc._pll_input() == "HSE" else 16_000_000
    if m < 2 or q < 2:
        return 0
    vco = source * n
    return vco // (m * q) if vco % (m * q) == 0 else vco / (m * q)
