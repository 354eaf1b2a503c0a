"""The emulated board's USB device as a host controller sees it: `EmulatedUsbDevice`, a
latpanel.usbip.backend.UsbDeviceBackend over the OTG_FS model (latpanel/emu/native_otg_fs.c) with
the real firmware behind it, so that the USB/IP server can export the emulated board.

    dev = panel.usb_device()           # EmulatedPanel: a fresh device on the bus
    dev.bus_reset()
    dev.control(setup_packet(0x00, SET_ADDRESS, 5), b"")

It drives the model as a host controller does, one transaction at a time, with the address it
gave the device and the data toggles a host keeps (DATA0 after a reset, SET_CONFIGURATION,
SET_INTERFACE and CLEAR_FEATURE(ENDPOINT_HALT); a control transfer's stages DATA1 first):

- bus_reset(): reset signalling (GINTSTS.USBRST) for USB 2.0's minimum TDRST of 10 ms of emulated
  time, then its end (ENUMDNE); the device answers on address 0. The board must have attached
  first (its pull-up on, and the 48 MHz clock and the pins right, stm32f4.otg_fs.OtgFs.attach_problem):
  the firmware is run until it has, for at most ATTACH_NS.
- control(): the SETUP, IN packets until a short one or wLength, or the OUT data in 64-byte packets,
  then the status stage: each stage tried again while the device NAKs, the CPU run in STEP_NS steps
  in between, for at most STAGE_NS of emulated time (USB 2.0 9.2.6.4 allows 500 ms per data packet
  and 50 ms for a request without data; the firmware answers well within 2 ms, and a device that
  takes longer is a finding). A STALL in any stage gives None.
- transfer_out(): one OUT packet, tried for at most PACKET_NS while the device NAKs; after an ACK
  the CPU runs until the firmware has taken the packet out of the RxFIFO (or PACKET_NS).
- transfer_in(): one IN token, tried for at most PACKET_NS while the device NAKs (None: NAK). A
  packet with the other data PID than the host expects is a repeat the host drops (counted in
  `toggle_errors`), as a packet the device dropped for its PID (the model's DROPPED) is.

So emulated time moves only while the host talks to the device, in small steps: a NAK costs at
most PACKET_NS. Every call is made with the caller's lock held (`latpanel sim --usbip` serialises
them with the board's runner); this class takes none. A system reset of the chip takes the device
off the bus: every call then raises backend.DeviceGone, until the next bus_reset() or device list
(the descriptors), which take on the device the firmware attaches after its restart. The
descriptors come from the firmware (GET_DESCRIPTOR), read once per attachment and kept.
"""
from __future__ import annotations

from ..usbip.backend import SPEED_FULL, DeviceGone, EndpointHalted
from ..usbip.descriptors import (CLEAR_FEATURE, CONFIGURATION, DEVICE, GET_DESCRIPTOR, RECIP_ENDPOINT, RECIP_INTERFACE,
                                 REQ_IN, SET_ADDRESS, SET_CONFIGURATION, SET_INTERFACE, Configuration, Setup,
                                 setup_packet)
from .stm32f4.otg_fs import ACK, DROPPED, NAK, NONE, STALL

MS = 1_000_000  # ns
ATTACH_NS = 500 * MS   # the firmware's start (bootloader, CRC of the slot, clock) is well within
RESET_NS = 10 * MS     # TDRST, USB 2.0 7.1.7.5
STAGE_NS = 2 * MS
PACKET_NS = 200_000
STEP_NS = 20_000
EP0_SIZE = 64


class UsbNoAnswer(RuntimeError):
    """The device gave no handshake (wrong address, endpoint not configured, babble) or did not
    answer a control stage in time: what a host controller reports as a timeout or protocol error."""


class EmulatedUsbDevice:
    """The USB device of an EmulatedPanel (one attachment: EmulatedPanel.usb_device() makes one)."""

    def __init__(self, panel) -> None:
        self.panel = panel
        self.otg = panel.chip.otg_fs
        self.address = 0
        self.toggle_errors = 0
        self._generation = self.otg.generation
        self._reset = False
        self._toggles: dict[int, int] = {}  # endpoint address -> the PID of the next data packet
        self._device: bytes | None = None
        self._config: bytes | None = None

    # ---- the backend protocol

    def speed(self) -> int:
        return SPEED_FULL

    def _adopt(self) -> None:
        """After a chip reset the firmware attaches again: a new device on the same port, which the
        next import (its bus_reset) or device list (the descriptors) takes on. A session that held
        the old one has had DeviceGone already: its transfers poll every 1 ms frame."""
        if self.otg.generation != self._generation:
            self._generation = self.otg.generation
            self._reset = False
            self._device = self._config = None
            self._toggles.clear()

    def device_descriptor(self) -> bytes:
        self._adopt()
        if self._device is None:
            self._ensure_reset()
            d = self.control(setup_packet(REQ_IN, GET_DESCRIPTOR, DEVICE << 8, 0, 18), b"")
            if d is None or len(d) != 18:
                raise UsbNoAnswer(f"GET_DESCRIPTOR(device) gave {d!r}")
            self._device = d
        return self._device

    def configuration_descriptor(self) -> bytes:
        self._adopt()
        if self._config is None:
            self._ensure_reset()
            head = self.control(setup_packet(REQ_IN, GET_DESCRIPTOR, CONFIGURATION << 8, 0, 9), b"")
            if head is None or len(head) != 9:
                raise UsbNoAnswer(f"GET_DESCRIPTOR(configuration, 9) gave {head!r}")
            total = head[2] | head[3] << 8
            whole = self.control(setup_packet(REQ_IN, GET_DESCRIPTOR, CONFIGURATION << 8, 0, total), b"")
            if whole is None or len(whole) != total:
                raise UsbNoAnswer(f"GET_DESCRIPTOR(configuration, {total}) gave {len(whole or b'')} bytes")
            self._config = whole
        return self._config

    def bus_reset(self) -> None:
        self._adopt()
        self._attach()
        self.otg.bus_reset(False)
        self._run(RESET_NS)
        self.otg.bus_reset(True)
        self._until(lambda: not self.otg.read(0x14, 4) & (1 << 13), STAGE_NS)  # ENUMDNE taken
        self.address = 0
        self._toggles.clear()
        self._reset = True

    def control(self, setup: bytes, data_out: bytes) -> bytes | None:
        self._ensure_reset()
        s = Setup.parse(bytes(setup))
        r = self._retry(lambda: (self.otg.setup(self.address, bytes(setup)),), STAGE_NS, again=(NONE,))[0]
        if r != ACK:
            raise UsbNoAnswer(f"no handshake to the SETUP {bytes(setup).hex()} (address {self.address})")
        self._toggles[0x00] = self._toggles[0x80] = 1
        if s.is_in and s.length > 0:
            data = bytearray()
            while True:
                r, chunk = self._in(0x80, min(EP0_SIZE, s.length - len(data)), STAGE_NS)
                if r == STALL:
                    return None
                if r != ACK:
                    raise UsbNoAnswer(f"no data stage for {bytes(setup).hex()}")
                data += chunk
                if len(chunk) < EP0_SIZE or len(data) >= s.length:
                    break
            r = self._out(0x00, b"", STAGE_NS)
            if r == STALL:
                return None
            if r not in (ACK, DROPPED):
                raise UsbNoAnswer(f"no status stage (OUT) for {bytes(setup).hex()}")
            return bytes(data)
        data_out = bytes(data_out)
        for k in range(0, len(data_out), EP0_SIZE):
            r = self._out(0x00, data_out[k:k + EP0_SIZE], STAGE_NS)
            if r == STALL:
                return None
            if r not in (ACK, DROPPED):
                raise UsbNoAnswer(f"the data stage of {bytes(setup).hex()} was not taken")
        r, chunk = self._in(0x80, 0, STAGE_NS)
        if r == STALL:
            return None
        if r != ACK or chunk:
            raise UsbNoAnswer(f"no zero-length status stage (IN) for {bytes(setup).hex()}")
        self._after_request(s)
        return b""

    def transfer_out(self, ep: int, data: bytes) -> bool:
        self._check()
        r = self._out(ep, bytes(data), PACKET_NS)
        if r == STALL:
            raise EndpointHalted(f"endpoint 0x{ep:02x}")
        if r == NAK:
            return False
        if r not in (ACK, DROPPED):
            raise UsbNoAnswer(f"no handshake from endpoint 0x{ep:02x} (OUT)")
        self._until(lambda: self.otg.rx_words() == 0, PACKET_NS)
        return True

    def transfer_in(self, ep: int, max_len: int) -> bytes | None:
        self._check()
        r, data = self._in(ep, max_len, PACKET_NS)
        if r == STALL:
            raise EndpointHalted(f"endpoint 0x{ep:02x}")
        if r == NAK:
            return None
        if r != ACK:
            raise UsbNoAnswer(f"no handshake from endpoint 0x{ep:02x} (IN; a packet over {max_len} bytes?)")
        return data

    # ---- what a host controller does

    def _out(self, ep: int, data: bytes, budget_ns: int) -> int:
        pid = self._toggles.get(ep, 0)
        r = self._retry(lambda: (self.otg.out(self.address, ep, data, pid),), budget_ns)[0]
        if r == DROPPED:
            self.toggle_errors += 1  # the device took it for a repeat: the host goes on as after an ACK
        if r in (ACK, DROPPED):
            self._toggles[ep] = pid ^ 1
        return r

    def _in(self, ep: int, cap: int, budget_ns: int) -> tuple[int, bytes]:
        r, data, pid = self._retry(lambda: self.otg.in_(self.address, ep, cap), budget_ns)
        if r != ACK:
            return r, b""
        if pid != self._toggles.get(ep, 0):
            self.toggle_errors += 1  # the repeat of a packet already taken: ACKed and dropped
            return NAK, b""
        self._toggles[ep] = pid ^ 1
        return r, data

    def _after_request(self, s: Setup) -> None:
        """What the host keeps of a request the device accepted."""
        recipient = s.request_type & 0x1F
        if s.request_type == 0x00 and s.request == SET_ADDRESS:
            self.address = s.value & 0x7F
        elif s.request_type == 0x00 and s.request == SET_CONFIGURATION:
            self._toggles = {ep: t for ep, t in self._toggles.items() if ep & 0x0F == 0}
        elif recipient == RECIP_ENDPOINT and s.request == CLEAR_FEATURE and s.value == 0:
            self._toggles[s.index & 0x8F] = 0
        elif recipient == RECIP_INTERFACE and s.request == SET_INTERFACE and self._config is not None:
            for itf in Configuration.parse(self._config).interfaces:
                if itf.number == (s.index & 0xFF):
                    for e in itf.endpoints:
                        self._toggles[e.address] = 0

    def _retry(self, op, budget_ns: int, again=(NAK,)):
        spent = 0
        while True:
            result = op()
            if result[0] not in again or spent >= budget_ns:
                return result
            self._run(STEP_NS)
            spent += STEP_NS

    def _until(self, done, budget_ns: int) -> bool:
        spent = 0
        while not done():
            if spent >= budget_ns:
                return False
            self._run(STEP_NS)
            spent += STEP_NS
        return True

    def _run(self, ns: int) -> None:
        self.panel.advance(ns)
        self._check_generation()

    def _attach(self) -> None:
        problem = self.otg.attach_problem()
        spent = 0
        while problem is not None and spent < ATTACH_NS:
            self._run(MS)
            spent += MS
            problem = self.otg.attach_problem()
        if problem is not None:
            raise UsbNoAnswer(f"the emulated board's USB device is not on the bus: {problem}")

    def _ensure_reset(self) -> None:
        self._check_generation()
        if not self._reset:
            self.bus_reset()

    def _check_generation(self) -> None:
        if self.otg.generation != self._generation:
            raise DeviceGone("the emulated STM32F4 reset: its USB device left the bus")

    def _check(self) -> None:
        self._check_generation()
        if not self._reset:
            raise UsbNoAnswer("the device has not been reset yet (bus_reset first)")
