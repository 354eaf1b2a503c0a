"""The simulated board's USB device, for the USB/IP server: the firmware's own USB device core
(firmware/src/usb) on the host port's controller model (firmware/ports/host/lp_usb_host.h), compiled
into the simulator library, behind latpanel.usbip.backend.UsbDeviceBackend.

    device = SimUsbDevice(panel, hold=runner.reading)   # the panel's link is its USB device now
    UsbipServer([device]).start()

Nothing here knows a descriptor or a request: every answer is the C core's. This module only
turns the server's calls into lp_usb_host_* calls, under `hold` (the runner's panel lock: the
worker thread advances the same firmware), and adds what a bus gives a device besides packets:

- **The main loop between transactions.** On a board the main loop runs all the time, so a receive
  slot the engine freed, or a reply it wrote, shows at the next transaction. Here the firmware runs
  only when the runner advances it; so when an endpoint NAKs, the main loop runs once
  (lpsim_poll: no virtual time passes, as packet handling takes none in the simulator) and the
  transaction is tried again. A second NAK stands: the device really has no room (its receive
  slots wait for frame buffers, i.e. for the refresh) or nothing to send.
- **Resets drop the device off the bus.** Each program start attaches a fresh device
  (lpsim_usb_attachments counts them). A call after one raises DeviceGone, so the server ends the
  session, and the host enumerates the new device on its next import, as a host does after a
  board's reset.
- **Enumeration before export.** A device exported by usbipd is enumerated already; the
  descriptors the server lists come from GET_DESCRIPTOR requests to the core, made with a bus
  reset whenever the device is new.

`on_stream(bytes)` sees the stream bytes the host sent on the protocol's OUT endpoints (a HID
report's payload without its count byte): the runner's SentFrames tap for pictures beside the
source.
"""
from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Callable

from ..usbip.backend import SPEED_FULL, DeviceGone, EndpointHalted
from ..usbip.descriptors import (BULK, CLASS_CDC_DATA, CLASS_HID, CLASS_VENDOR, CONFIGURATION, DEVICE, GET_DESCRIPTOR,
                                  INTERRUPT, REQ_IN, Configuration, setup_packet)


class NoHandshake(Exception):
    """The controller model gave no handshake (lp_usb_host.h's -2): the device was not reset, the
    endpoint is not open in this configuration, or the transaction was malformed. The server
    completes the URB with an error (-EPROTO)."""


def declare(lib) -> None:
    """The prototypes of lpsim.h's USB part and of lp_usb_host.h, on a loaded simulator library."""
    u8p, szp = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_size_t)
    lib.lpsim_usb_attach.restype = None
    lib.lpsim_usb_attach.argtypes = []
    lib.lpsim_usb_attachments.restype = ctypes.c_uint32
    lib.lpsim_usb_attachments.argtypes = []
    lib.lpsim_poll.restype = ctypes.c_int
    lib.lpsim_poll.argtypes = []
    lib.lp_usb_host_bus_reset.restype = None
    lib.lp_usb_host_bus_reset.argtypes = []
    lib.lp_usb_host_setup.restype = ctypes.c_int
    lib.lp_usb_host_setup.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t, u8p, ctypes.c_size_t, szp]
    lib.lp_usb_host_out.restype = ctypes.c_int
    lib.lp_usb_host_out.argtypes = [ctypes.c_uint8, ctypes.c_char_p, ctypes.c_size_t]
    lib.lp_usb_host_in.restype = ctypes.c_int
    lib.lp_usb_host_in.argtypes = [ctypes.c_uint8, u8p, ctypes.c_size_t, szp]


class SimUsbDevice:
    """UsbDeviceBackend over a SimPanel's library (see the module docstring)."""

    def __init__(self, panel, hold: Callable[[], contextlib.AbstractContextManager] | None = None,
                 on_stream: Callable[[bytes], None] | None = None) -> None:
        self._lib = lib = panel._lib
        declare(lib)
        self._hold = hold or contextlib.nullcontext
        self.on_stream = on_stream
        self._buf = (ctypes.c_uint8 * 4096)()
        self._count = ctypes.c_size_t(0)
        self._session = None  # the attachment the host's bus reset was for
        self._described = None  # the attachment the descriptors below are from
        self._device = self._config = b""
        self._streams: dict[int, bool] = {}  # OUT endpoint -> carries HID reports
        with self._hold():
            lib.lpsim_usb_attach()
            self._enumerate()

    # ---- enumeration, for the server's device list
    def _enumerate(self) -> None:
        """Bus reset and GET_DESCRIPTOR (device, configuration) on a device not described yet."""
        lib = self._lib
        now = lib.lpsim_usb_attachments()
        if self._described == now:
            return
        lib.lp_usb_host_bus_reset()
        self._device = self._get_descriptor(DEVICE, 18)
        head = self._get_descriptor(CONFIGURATION, 9)
        self._config = self._get_descriptor(CONFIGURATION, int.from_bytes(head[2:4], "little"))
        self._described = now
        self._session = None  # a host that held the old device has lost it
        self._streams = {}
        for intf in Configuration.parse(self._config).defaults():
            if intf.interface_class in (CLASS_CDC_DATA, CLASS_VENDOR, CLASS_HID):
                for ep in intf.endpoints:
                    if not ep.address & 0x80 and ep.type in (BULK, INTERRUPT):
                        self._streams[ep.address] = intf.interface_class == CLASS_HID

    def _get_descriptor(self, kind: int, length: int) -> bytes:
        got = self._setup(setup_packet(REQ_IN, GET_DESCRIPTOR, kind << 8, 0, length), b"")
        if got is None or len(got) < min(length, 2):
            raise NoHandshake(f"the firmware's USB core did not answer GET_DESCRIPTOR({kind})")
        return got

    def device_descriptor(self) -> bytes:
        with self._hold():
            self._enumerate()
            return self._device

    def configuration_descriptor(self) -> bytes:
        with self._hold():
            self._enumerate()
            return self._config

    def speed(self) -> int:
        return SPEED_FULL

    # ---- the host's transactions
    def _check(self) -> None:
        if self._session is None or self._lib.lpsim_usb_attachments() != self._session:
            raise DeviceGone("the simulated board reset: its USB device left the bus")

    def bus_reset(self) -> None:
        with self._hold():
            self._enumerate()  # a device that came back is described first (that resets it too)
            self._lib.lp_usb_host_bus_reset()
            self._session = self._lib.lpsim_usb_attachments()

    def _setup(self, setup: bytes, data_out: bytes) -> bytes | None:
        length = int.from_bytes(setup[6:8], "little")
        if setup[0] & 0x80 and length > len(self._buf):
            self._buf = (ctypes.c_uint8 * length)()
        rc = self._lib.lp_usb_host_setup(bytes(setup), bytes(data_out), len(data_out), self._buf,
                                         length if setup[0] & 0x80 else 0, ctypes.byref(self._count))
        if rc == -1:
            return None
        if rc != 0:
            raise NoHandshake(f"no handshake for the control request {bytes(setup).hex()}")
        return bytes(self._buf[:self._count.value]) if setup[0] & 0x80 else b""

    def control(self, setup: bytes, data_out: bytes) -> bytes | None:
        with self._hold():
            self._check()
            got = self._setup(setup, data_out)
            self._check()  # a request may reset the board (none does today; a SET_REPORT could)
            return got

    def transfer_out(self, ep: int, data: bytes) -> bool:
        data = bytes(data)
        with self._hold():
            self._check()
            rc = self._lib.lp_usb_host_out(ep, data, len(data))
            if rc == 1 and not self._poll():
                rc = self._lib.lp_usb_host_out(ep, data, len(data))
            self._check()
            if rc == 0 and self.on_stream is not None and ep in self._streams:
                hid = self._streams[ep]
                payload = data[1:1 + data[0]] if hid and data and data[0] < len(data) else (b"" if hid else data)
                if payload:
                    self.on_stream(payload)
        return self._result(rc, ep)

    def transfer_in(self, ep: int, max_len: int) -> bytes | None:
        with self._hold():
            self._check()
            if max_len > len(self._buf):
                self._buf = (ctypes.c_uint8 * max_len)()
            rc = self._lib.lp_usb_host_in(ep, self._buf, max_len, ctypes.byref(self._count))
            if rc == 1 and not self._poll():
                rc = self._lib.lp_usb_host_in(ep, self._buf, max_len, ctypes.byref(self._count))
            self._check()
            got = bytes(self._buf[:self._count.value]) if rc == 0 else None
        return got if self._result(rc, ep) else None

    def _poll(self) -> bool:
        """The main loop once; True when it reset the board (the device is gone then)."""
        return bool(self._lib.lpsim_poll())

    @staticmethod
    def _result(rc: int, ep: int) -> bool:
        if rc == -1:
            raise EndpointHalted(f"endpoint 0x{ep:02X} is halted")
        if rc == -2:
            raise NoHandshake(f"no handshake from endpoint 0x{ep:02X}")
        return rc == 0
