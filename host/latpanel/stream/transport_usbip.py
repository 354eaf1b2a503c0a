"""`usbip://HOST[:PORT]/BUSID[?interface=cdc|bulk|hid]`: a panel's USB device imported over USB/IP
(latpanel.usbip.client) with no kernel driver, as a Transport like the others in transport.py.

    open_usbip("usbip://127.0.0.1:3240/1-1?interface=cdc")

PORT defaults to 3240 (usbipd's); HOST may be a name, an IPv4 address or [IPv6]. The interface is
found by class in the configuration descriptor (GET_DESCRIPTOR on EP0):
- `cdc`: the CDC data interface (class 0x0A) with a bulk IN and a bulk OUT endpoint; its
  communication interface (the CDC union's, class 0x02) gets SET_CONTROL_LINE_STATE(DTR);
- `bulk`: the vendor interface (class 0xFF) with a bulk IN and OUT endpoint;
- `hid`: the HID interface (class 0x03) with a 64-byte interrupt IN endpoint, and an interrupt OUT
  endpoint (without one, reports go out as SET_REPORT(Output) on EP0); the byte stream travels in
  SPEC section 6's 64-byte reports (latpanel.protocol.hid), unnumbered (no report id on the wire).
Without `interface=` the first of cdc, bulk, hid that the device has is used. Then SET_CONFIGURATION
with the configuration's value.

Writes are pipelined: a write submits its OUT URBs (up to OUT_URB_BYTES each, or one per HID
report) and returns while up to OUT_IN_FLIGHT of them are pending, like a serial driver's buffer;
an OUT URB that fails, or is not done within write_timeout, raises TransportGone (on that write or
the next); while a write waits, what the device sends is taken in for the next read. Reads keep
IN_IN_FLIGHT one-packet IN URBs pending all the time, as Linux's cdc-acm does (a URB of one
wMaxPacketSize completes on every packet, so no data waits in a half-full URB for a short packet);
read(timeout) returns what the completed ones carry, b"" when none completed in time, and
resubmits them. A lost connection, a refused or failed URB (STALL, -ESHUTDOWN…) raises
TransportGone; an address, busid or interface that is not there raises PortUnavailable, a URL that
is not of the form PortMalformed (PortUnavailable where transport.py has no PortMalformed).
"""
from __future__ import annotations

import socket
import time
from collections import deque
from urllib.parse import parse_qs, urlsplit

from ..protocol.hid import REPORT_SIZE, report_bytes, to_reports
from ..usbip import wire
from ..usbip.client import Disconnected, ImportRefused, UrbTimeout, UsbipDevice, UsbipError, list_devices
from ..usbip.descriptors import (BULK, CLASS_CDC_DATA, CLASS_HID, CLASS_VENDOR, CONFIGURATION, GET_DESCRIPTOR,
                                 INTERRUPT, REQ_CLASS, REQ_IN, RECIP_INTERFACE, SET_CONFIGURATION, Configuration,
                                 DescriptorError, Interface, cdc_union_control, setup_packet)
from . import transport as _transport
from .transport import PortUnavailable, Transport, TransportGone

PortMalformed = getattr(_transport, "PortMalformed", PortUnavailable)

INTERFACES = ("cdc", "bulk", "hid")
OUT_URB_BYTES = 4096
OUT_IN_FLIGHT = 4
IN_IN_FLIGHT = 4
CONNECT_TIMEOUT_S = 5.0
CONTROL_TIMEOUT_S = 2.0
BUSY_WAIT_S = 1.0  # a device held by a client that has just closed: the server releases it within ms
PUMP_S = 0.005  # a write that waits for the device takes in what the device sent this often

SET_LINE_CODING, SET_CONTROL_LINE_STATE = 0x20, 0x22  # CDC PSTN 1.2 table 13
SET_REPORT, REPORT_OUTPUT = 0x09, 2  # HID 1.11 section 7.2
DTR = 0x0001


def parse_usbip_url(port: str) -> tuple[str, int, str, str | None]:
    """(host, tcp port, busid, interface or None) of a usbip:// port; PortMalformed otherwise."""
    example = "usbip://127.0.0.1:3240/1-1?interface=cdc"
    try:
        url = urlsplit(port)
        tcp_port = url.port
    except ValueError as exc:
        raise PortMalformed(f"--port {port}: {exc} (expected e.g. {example})") from None
    if url.scheme != "usbip" or not url.hostname:
        raise PortMalformed(f"--port {port}: expected usbip://HOST[:PORT]/BUSID, e.g. {example}")
    busid = url.path.strip("/")
    if not busid or "/" in busid:
        raise PortMalformed(f"--port {port}: expected one BUSID after the host, e.g. {example}")
    interface = None
    if url.query:
        query = parse_qs(url.query, keep_blank_values=True)
        unknown = set(query) - {"interface"}
        if unknown or len(query.get("interface", [])) != 1:
            raise PortMalformed(f"--port {port}: the only option is interface=cdc|bulk|hid")
        interface = query["interface"][0]
        if interface not in INTERFACES:
            raise PortMalformed(f"--port {port}: interface={interface}: is one of cdc, bulk, hid")
    return url.hostname, tcp_port or wire.USBIP_PORT, busid, interface


def _bulk_pair(intf: Interface):
    return intf.endpoint(BULK, False), intf.endpoint(BULK, True)


def find_interface(config: Configuration, wanted: str | None) -> tuple[str, Interface]:
    """The interface to stream through; PortUnavailable naming what the device has otherwise."""
    def candidates(kind: str):
        for intf in config.defaults():
            if kind == "cdc" and intf.interface_class == CLASS_CDC_DATA and all(_bulk_pair(intf)):
                yield intf
            elif kind == "bulk" and intf.interface_class == CLASS_VENDOR and all(_bulk_pair(intf)):
                yield intf
            elif kind == "hid" and intf.interface_class == CLASS_HID and intf.endpoint(INTERRUPT, True):
                yield intf

    for kind in [wanted] if wanted else INTERFACES:
        intf = next(candidates(kind), None)
        if intf is not None:
            return kind, intf
    have = ", ".join(f"{i.number}: class {i.interface_class:02X}/{i.interface_subclass:02X}/"
                     f"{i.interface_protocol:02X}" for i in config.defaults()) or "none"
    what = {"cdc": "CDC data interface (class 0x0A) with bulk IN and OUT endpoints",
            "bulk": "vendor interface (class 0xFF) with bulk IN and OUT endpoints",
            "hid": "HID interface (class 0x03) with an interrupt IN endpoint",
            None: "CDC data, vendor bulk or HID interface"}[wanted]
    raise PortUnavailable(f"the device has no {what} (its interfaces: {have})")


class UsbipTransport(Transport):
    def __init__(self, device: UsbipDevice, kind: str, interface: Interface, name: str,
                 write_timeout: float = 2.0) -> None:
        self.device, self.kind, self.interface, self.name = device, kind, interface, name
        self.write_timeout = write_timeout
        if kind == "hid":
            self.ep_in = interface.endpoint(INTERRUPT, True)
            self.ep_out = interface.endpoint(INTERRUPT, False)  # None: SET_REPORT on EP0
        else:
            self.ep_out, self.ep_in = _bulk_pair(interface)
        self.packet = self.ep_in.max_packet or 64
        self._out: deque = deque()  # pending OUT URBs, oldest first: (urb, deadline)
        self._in: deque = deque()  # pending IN URBs, oldest first
        self._rx = bytearray()  # received, not yet read
        self._closed = False

    # ---- writing
    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportGone(f"{self.name}: closed")
        data = bytes(data)
        if self.kind == "hid":
            chunks = to_reports(data)
        else:
            chunks = [data[k:k + OUT_URB_BYTES] for k in range(0, len(data), OUT_URB_BYTES)]
        for chunk in chunks:
            self._reap_out(OUT_IN_FLIGHT - 1)
            try:
                if self.ep_out is not None:
                    urb = self.device.submit(self.ep_out.address, wire.DIR_OUT, data=chunk)
                else:
                    setup = setup_packet(REQ_CLASS | RECIP_INTERFACE, SET_REPORT, REPORT_OUTPUT << 8,
                                         self.interface.number, len(chunk))
                    urb = self.device.submit(0, wire.DIR_OUT, data=chunk, setup=setup)
            except UsbipError as exc:
                raise self._gone(exc) from None
            self._out.append((urb, time.monotonic() + self.write_timeout))
        self._reap_out(OUT_IN_FLIGHT)

    def _reap_out(self, keep: int) -> None:
        """Check the finished OUT URBs; wait for the oldest while more than keep are pending."""
        while self._out:
            urb, deadline = self._out[0]
            while not urb.done and len(self._out) > keep:
                left = deadline - time.monotonic()
                if left <= 0:
                    self._unlink_quietly(urb)
                    raise self._gone(f"write not done within {self.write_timeout} s")
                if not urb.wait(min(left, PUMP_S)):
                    self._take_in()  # keep receiving while a write waits (the device may need it)
            if not urb.done:
                return
            self._out.popleft()
            try:
                urb.check()
            except UsbipError as exc:
                raise self._gone(exc) from None

    # ---- reading
    def _fill_in(self) -> None:
        while len(self._in) < IN_IN_FLIGHT:
            length = REPORT_SIZE if self.kind == "hid" else self.packet
            try:
                self._in.append(self.device.submit(self.ep_in.address, wire.DIR_IN, length))
            except UsbipError as exc:
                raise self._gone(exc) from None

    def _take_in(self) -> None:
        """Move the data of the completed IN URBs (oldest first) to the receive buffer and submit
        new ones in their place."""
        while self._in and self._in[0].done:
            urb = self._in.popleft()
            try:
                urb.check()
            except UsbipError as exc:
                raise self._gone(exc) from None
            if self.kind == "hid":
                if not urb.data:
                    continue
                got = report_bytes(urb.data.ljust(REPORT_SIZE, b"\x00")[:REPORT_SIZE])
                self._rx += b"\x00" if got is None else got  # count > 63: the partial frame ends here
            else:
                self._rx += urb.data
        self._fill_in()

    def read(self, timeout: float) -> bytes:
        if self._closed:
            raise TransportGone(f"{self.name}: closed")
        self._fill_in()
        if not self._rx:
            self._in[0].wait(max(0.0, timeout))
        self._take_in()
        out, self._rx = bytes(self._rx), bytearray()
        try:
            self._reap_out(OUT_IN_FLIGHT)  # a failed write shows up here too
        except TransportGone:
            if out:
                return out  # hand over what came; the next call raises
            raise
        return out

    # ---- end
    def _gone(self, why) -> TransportGone:
        return TransportGone(f"{self.name}: {why}")

    def _unlink_quietly(self, urb) -> None:
        try:
            self.device.unlink(urb, timeout=0.5)
        except UsbipError:
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + self.write_timeout  # let the last writes reach the device
        for urb, _ in self._out:
            if not urb.wait(max(0.0, deadline - time.monotonic())):
                break
        self.device.close()


def open_usbip(port: str, write_timeout: float = 2.0) -> UsbipTransport:
    host, tcp_port, busid, wanted = parse_usbip_url(port)
    deadline = time.monotonic() + BUSY_WAIT_S
    while True:
        try:
            device = UsbipDevice.open(host, busid, tcp_port, timeout=CONNECT_TIMEOUT_S)
            break
        except ImportRefused:
            in_use, problem = _busid_problem(host, tcp_port, busid)
            if not in_use or time.monotonic() >= deadline:
                raise PortUnavailable(f"cannot open {port}: {problem}") from None
            time.sleep(0.05)  # a client that just let go: the server is still releasing it
        except (OSError, wire.WireError, UsbipError) as exc:
            raise PortUnavailable(f"cannot open {port}: {exc}") from None
    try:
        head = device.control(setup_packet(REQ_IN, GET_DESCRIPTOR, CONFIGURATION << 8, 0, 9), 9, CONTROL_TIMEOUT_S)
        if len(head) < 4:
            raise DescriptorError(f"the configuration descriptor's first {len(head)} bytes")
        total = int.from_bytes(head[2:4], "little")
        raw = device.control(setup_packet(REQ_IN, GET_DESCRIPTOR, CONFIGURATION << 8, 0, total), total,
                             CONTROL_TIMEOUT_S)
        config = Configuration.parse(raw)
        kind, intf = find_interface(config, wanted)
        if kind == "hid" and intf.endpoint(INTERRUPT, True).max_packet != REPORT_SIZE:
            size = intf.endpoint(INTERRUPT, True).max_packet
            raise PortUnavailable(f"the HID interface's IN endpoint carries {size}-byte packets, "
                                  f"SPEC section 6's reports are {REPORT_SIZE}")
        device.control(setup_packet(0, SET_CONFIGURATION, config.value), b"", CONTROL_TIMEOUT_S)
        if kind == "cdc":
            control_if = cdc_union_control(config, intf.number)
            if control_if is not None:
                try:
                    device.control(setup_packet(REQ_CLASS | RECIP_INTERFACE, SET_CONTROL_LINE_STATE, DTR, control_if),
                                   b"", CONTROL_TIMEOUT_S)
                except UsbipError as exc:
                    if getattr(exc, "status", None) != -wire.EPIPE:  # a STALL: the request is optional
                        raise
    except PortUnavailable as exc:
        device.close()
        raise PortUnavailable(f"cannot open {port}: {exc}") from None
    except (UsbipError, DescriptorError, UrbTimeout, Disconnected) as exc:
        device.close()
        raise PortUnavailable(f"cannot open {port}: {exc}") from None
    except BaseException:
        device.close()
        raise
    return UsbipTransport(device, kind, intf, port, write_timeout)


def _busid_problem(host: str, tcp_port: int, busid: str) -> tuple[bool, str]:
    """(whether busid exists and is held by another client, why the import was refused)."""
    try:
        busids = [d.busid for d in list_devices(host, tcp_port, timeout=CONNECT_TIMEOUT_S)]
    except (OSError, wire.WireError, socket.timeout):
        return False, f"the server refused to export {busid}"
    if busid in busids:
        return True, f"{busid} is in use by another client"
    return False, f"no device {busid} there (it exports: {', '.join(busids) or 'nothing'})"
