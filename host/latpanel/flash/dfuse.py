"""ST's DfuSe (DFU 1.1a with ST's extensions, AN3156) over pyusb: what the STM32's ROM bootloader
speaks. This module knows the protocol, not latpanel's memory map (that is dfu.py).

    parse_memory_layout(text)  the alt setting's string "@Internal Flash  /0x08000000/04*016Kg,..."
    find_devices(vid, pid, backend), read_string(dev, index)  what is on the bus
    open_device(dev, serial)   claim the DFU interface, select its internal-flash alt setting
    DfuseDevice  erase_sector, download, upload, leave; every step waits out dfuDNBUSY with the
                 device's bwPollTimeout and turns dfuERROR into DfuseStatusError after CLRSTATUS

Failures are DfuseError subclasses carrying one line; the caller decides the exit status.
"""
from __future__ import annotations

import errno
import re
import time
from dataclasses import dataclass

# DFU 1.1 class requests (bmRequestType 0x21 out / 0xA1 in, wIndex = interface number).
DFU_DNLOAD, DFU_UPLOAD, DFU_GETSTATUS, DFU_CLRSTATUS, DFU_GETSTATE, DFU_ABORT = 1, 2, 3, 4, 5, 6
REQ_OUT, REQ_IN = 0x21, 0xA1

# DFU states.
APP_IDLE, APP_DETACH, DFU_IDLE, DFU_DNLOAD_SYNC, DFU_DNBUSY, DFU_DNLOAD_IDLE = 0, 1, 2, 3, 4, 5
DFU_MANIFEST_SYNC, DFU_MANIFEST, DFU_MANIFEST_WAIT_RESET, DFU_UPLOAD_IDLE, DFU_ERROR = 6, 7, 8, 9, 10
STATE_NAMES = {0: "appIDLE", 1: "appDETACH", 2: "dfuIDLE", 3: "dfuDNLOAD-SYNC", 4: "dfuDNBUSY",
               5: "dfuDNLOAD-IDLE", 6: "dfuMANIFEST-SYNC", 7: "dfuMANIFEST", 8: "dfuMANIFEST-WAIT-RESET",
               9: "dfuUPLOAD-IDLE", 10: "dfuERROR"}

# DFU status codes.
OK, ERR_TARGET, ERR_FILE, ERR_WRITE, ERR_ERASE, ERR_CHECK_ERASED, ERR_PROG, ERR_VERIFY = 0, 1, 2, 3, 4, 5, 6, 7
ERR_ADDRESS, ERR_NOTDONE, ERR_FIRMWARE, ERR_VENDOR, ERR_USBR, ERR_POR, ERR_UNKNOWN, ERR_STALLEDPKT = (
    8, 9, 10, 11, 12, 13, 14, 15)
STATUS_NAMES = {0: "OK", 1: "errTARGET", 2: "errFILE", 3: "errWRITE", 4: "errERASE", 5: "errCHECK_ERASED",
                6: "errPROG", 7: "errVERIFY", 8: "errADDRESS", 9: "errNOTDONE", 10: "errFIRMWARE",
                11: "errVENDOR", 12: "errUSBR", 13: "errPOR", 14: "errUNKNOWN", 15: "errSTALLEDPKT"}

# DfuSe commands: a DNLOAD with wBlockNum 0 whose first byte says which.
CMD_GET, CMD_SET_ADDRESS, CMD_ERASE, CMD_READ_UNPROTECT = 0x00, 0x21, 0x41, 0x92

DFU_FUNCTIONAL_DESCRIPTOR = 0x21
DFUSE_VERSION = 0x011A  # bcdDFUVersion of a DfuSe device; plain DFU 1.1 is 0x0110
DFU_CLASS, DFU_SUBCLASS, DFU_MODE_PROTOCOL = 0xFE, 0x01, 0x02

CONTROL_TIMEOUT_MS = 5000
# A sector erase on an STM32F4 takes up to ~2 s (128 KB, x32); the ROM reports bwPollTimeout for it.
# Past this much waiting in dfuDNBUSY for one request the device is considered hung.
BUSY_LIMIT_S = 30.0
BUSY_POLL_LIMIT = 10000  # a device answering bwPollTimeout 0 forever must not spin us forever

sleep = time.sleep  # tests replace it with the device model's virtual clock


class DfuseError(Exception):
    """A failure talking to the device; str() is one line."""


class DfuseUsbError(DfuseError):
    """The USB transfer itself failed (stall, timeout, device gone)."""

    def __init__(self, message: str, errno_: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno_


class DfuseStatusError(DfuseError):
    """The device executed a request and reported failure (dfuERROR with bStatus)."""

    def __init__(self, what: str, status: int) -> None:
        super().__init__(f"{what} failed: device status {STATUS_NAMES.get(status, status)}")
        self.what = what
        self.status = status


class DfuseDeviceError(DfuseError):
    """The device is not what we need (not DfuSe, no internal flash, unreadable layout)."""


# ---- the memory layout string (UM0424 / AN3156: "@name/addr/NN*SSSut,...[/addr/...]")

@dataclass(frozen=True)
class Sector:
    address: int
    size: int
    readable: bool
    erasable: bool
    writable: bool

    @property
    def end(self) -> int:
        return self.address + self.size


@dataclass(frozen=True)
class MemoryLayout:
    name: str
    sectors: tuple[Sector, ...]

    def covering(self, address: int, length: int) -> list[Sector]:
        """The sectors [address, address + length) touches, in order; ValueError naming the first
        byte no sector holds."""
        assert length > 0
        out: list[Sector] = []
        at, end = address, address + length
        for sector in self.sectors:
            if sector.end <= at or sector.address >= end:
                continue
            if sector.address > at:
                break
            out.append(sector)
            at = sector.end
            if at >= end:
                return out
        raise ValueError(f"0x{at:08x} is not in {self.name!r} ({self.describe()})")

    def describe(self) -> str:
        spans: list[list[int]] = []
        for sector in self.sectors:
            if spans and spans[-1][1] == sector.address:
                spans[-1][1] = sector.end
            else:
                spans.append([sector.address, sector.end])
        total = sum(s.size for s in self.sectors)
        where = ", ".join(f"0x{a:08x}-0x{b - 1:08x}" for a, b in spans)
        return f"{where}: {total // 1024} KB in {len(self.sectors)} sectors"


_UNIT = {" ": 1, "B": 1, "K": 1024, "M": 1024 * 1024}
_SEGMENT = re.compile(r"^\s*(\d+)\s*\*\s*(\d+)\s*([ BKM]?)\s*([a-g])\s*$")


def parse_memory_layout(text: str) -> MemoryLayout:
    """Parses an alt setting's DfuSe string; ValueError (one line) when it is malformed."""
    if not text.startswith("@"):
        raise ValueError(f"not a DfuSe memory layout (no leading '@'): {text!r}")
    parts = text[1:].split("/")
    if len(parts) < 3 or len(parts) % 2 == 0:
        raise ValueError(f"DfuSe memory layout {text!r}: expected '@name/address/sectors[/address/sectors...]'")
    name = parts[0].strip()
    sectors: list[Sector] = []
    for address_text, segments_text in zip(parts[1::2], parts[2::2]):
        try:
            address = int(address_text.strip(), 16)
        except ValueError:
            raise ValueError(f"DfuSe memory layout {text!r}: bad address {address_text!r}") from None
        for segment in segments_text.split(","):
            m = _SEGMENT.match(segment)
            if not m:
                raise ValueError(f"DfuSe memory layout {text!r}: bad sector group {segment!r} (expected NN*SSSKg)")
            count, size = int(m.group(1)), int(m.group(2)) * _UNIT[m.group(3) or " "]
            kind = ord(m.group(4)) - ord("a") + 1  # a..g = bits: 1 readable, 2 erasable, 4 writable
            if count == 0 or size == 0:
                raise ValueError(f"DfuSe memory layout {text!r}: empty sector group {segment!r}")
            for _ in range(count):
                sectors.append(Sector(address, size, bool(kind & 1), bool(kind & 2), bool(kind & 4)))
                address += size
    return MemoryLayout(name, tuple(sectors))


# ---- the device

@dataclass(frozen=True)
class DfuStatus:
    status: int
    poll_timeout_ms: int
    state: int

    def __str__(self) -> str:
        return f"state {STATE_NAMES.get(self.state, self.state)}, status {STATUS_NAMES.get(self.status, self.status)}"


def _usb_errno(exc: Exception) -> int | None:
    return getattr(exc, "errno", None)


class DfuseDevice:
    """One opened DfuSe interface. All addresses are absolute (0x08000000...)."""

    def __init__(self, dev, interface: int, alt: int, transfer_size: int, layout: MemoryLayout,
                 serial: str | None) -> None:
        assert 0 < transfer_size <= 0xFFFF
        self.dev, self.interface, self.alt = dev, interface, alt
        self.transfer_size = transfer_size
        self.layout = layout
        self.serial = serial

    # -- raw requests

    def _ctrl(self, what: str, request_type: int, request: int, value: int, data_or_length):
        try:
            return self.dev.ctrl_transfer(request_type, request, value, self.interface, data_or_length,
                                          CONTROL_TIMEOUT_MS)
        except Exception as exc:  # usb.core.USBError and its USBTimeoutError; NotImplementedError
            if _is_usb_error(exc):
                raise DfuseUsbError(f"{what}: USB error: {exc}", _usb_errno(exc)) from None
            raise

    def get_status(self) -> DfuStatus:
        got = bytes(self._ctrl("GETSTATUS", REQ_IN, DFU_GETSTATUS, 0, 6))
        if len(got) != 6:
            raise DfuseUsbError(f"GETSTATUS: {len(got)} bytes back, expected 6")
        return DfuStatus(got[0], got[1] | (got[2] << 8) | (got[3] << 16), got[4])

    def clear_status(self) -> None:
        self._ctrl("CLRSTATUS", REQ_OUT, DFU_CLRSTATUS, 0, None)

    def get_state(self) -> int:
        got = bytes(self._ctrl("GETSTATE", REQ_IN, DFU_GETSTATE, 0, 1))
        if len(got) != 1:
            raise DfuseUsbError(f"GETSTATE: {len(got)} bytes back, expected 1")
        return got[0]

    def abort(self) -> None:
        self._ctrl("ABORT", REQ_OUT, DFU_ABORT, 0, None)

    def _dnload(self, what: str, block: int, data: bytes) -> None:
        assert 0 <= block <= 0xFFFF and len(data) <= self.transfer_size
        sent = self._ctrl(what, REQ_OUT, DFU_DNLOAD, block, data)
        if sent != len(data):
            raise DfuseUsbError(f"{what}: the device took {sent} of {len(data)} bytes")

    def _upload(self, what: str, block: int, length: int) -> bytes:
        assert 0 <= block <= 0xFFFF and 0 < length <= self.transfer_size
        return bytes(self._ctrl(what, REQ_IN, DFU_UPLOAD, block, length))

    # -- state handling

    def ensure_idle(self) -> None:
        """Brings the device to dfuIDLE from wherever an earlier run left it (dfuERROR: CLRSTATUS;
        a download, upload or manifestation in progress: ABORT)."""
        for _ in range(4):
            st = self.get_status()
            if st.state == DFU_IDLE:
                return
            if st.state == DFU_ERROR:
                self.clear_status()
            elif st.state == DFU_DNBUSY:
                sleep(st.poll_timeout_ms / 1000)
            elif st.state in (DFU_DNLOAD_SYNC, DFU_DNLOAD_IDLE, DFU_MANIFEST_SYNC, DFU_UPLOAD_IDLE):
                self.abort()
            else:
                raise DfuseDeviceError(f"the device is in {STATE_NAMES.get(st.state, st.state)}, not in DFU mode "
                                       "(it may need a reset into its bootloader)")
        raise DfuseDeviceError(f"the device does not return to dfuIDLE (last: {st})")

    def _finish(self, what: str) -> None:
        """After a DNLOAD: GETSTATUS starts the work (dfuDNBUSY), wait bwPollTimeout, repeat until
        the device is done. dfuERROR: CLRSTATUS (so the device takes requests again) and raise."""
        waited, polls = 0.0, 0
        st = self.get_status()
        while st.state == DFU_DNBUSY:
            polls += 1
            if polls > BUSY_POLL_LIMIT or waited > BUSY_LIMIT_S:
                raise DfuseUsbError(f"{what}: the device stays busy (dfuDNBUSY for {waited:.1f} s)")
            delay = st.poll_timeout_ms / 1000
            sleep(delay)
            waited += delay
            st = self.get_status()
        if st.state == DFU_ERROR or st.status != OK:
            try:
                self.clear_status()
            except DfuseUsbError:
                pass  # the error being reported matters more than the clean-up
            raise DfuseStatusError(what, st.status)
        if st.state != DFU_DNLOAD_IDLE:
            raise DfuseUsbError(f"{what}: unexpected {st} (expected dfuDNLOAD-IDLE)")

    def _command(self, what: str, payload: bytes) -> None:
        self._dnload(what, 0, payload)
        self._finish(what)

    # -- DfuSe operations

    def set_address(self, address: int) -> None:
        self._command(f"set address 0x{address:08x}", bytes([CMD_SET_ADDRESS]) + address.to_bytes(4, "little"))

    def erase_sector(self, address: int) -> None:
        self._command(f"erase of sector 0x{address:08x}", bytes([CMD_ERASE]) + address.to_bytes(4, "little"))

    def _spans(self, address: int, length: int):
        """(block number, address, size) for a transfer from `address`: full transfer-size blocks
        numbered from 2 after one set-address, and a shorter tail numbered 2 after its own
        set-address. AN3156 computes a block's address from wBlockNum times the *request's*
        length, ST's device library from the configured transfer size: both agree only when every
        block numbered above 2 is full size."""
        full, tail = divmod(length, self.transfer_size)
        for i in range(full):
            yield 2 + i, address + i * self.transfer_size, self.transfer_size, i == 0
        if tail:
            yield 2, address + full * self.transfer_size, tail, True

    def download(self, address: int, data: bytes, progress=None) -> None:
        """Writes data (into erased flash) at address."""
        data = bytes(data)
        for block, at, size, new_pointer in self._spans(address, len(data)):
            if new_pointer:
                self.set_address(at)
            chunk = data[at - address:at - address + size]
            what = f"write of {size} bytes at 0x{at:08x}"
            self._dnload(what, block, chunk)
            self._finish(what)
            if progress:
                progress(size)

    def upload(self, address: int, length: int, progress=None) -> bytes:
        """Reads length bytes from address."""
        out = bytearray()
        for block, at, size, new_pointer in self._spans(address, length):
            if new_pointer:
                self.ensure_idle()  # DNLOAD (set address) is refused in dfuUPLOAD-IDLE
                self.set_address(at)
                self.abort()  # UPLOAD is refused in dfuDNLOAD-IDLE
            got = self._upload(f"read of {size} bytes at 0x{at:08x}", block, size)
            if len(got) != size:
                raise DfuseUsbError(f"read of {size} bytes at 0x{at:08x}: the device sent {len(got)}")
            out += got
            if progress:
                progress(size)
        self.ensure_idle()
        return bytes(out)

    def leave(self, address: int) -> bool:
        """Leaves DFU mode and starts the code at address (DfuSe: set the pointer, zero-length
        DNLOAD, GETSTATUS starts manifestation and the device resets). True when the device
        answered dfuMANIFEST; False when it was gone before answering, which the ROM may do."""
        self.ensure_idle()
        self.set_address(address)
        self._dnload("leave DFU", 0, b"")
        try:
            st = self.get_status()
        except DfuseUsbError:
            return False  # it reset before the status stage: what leaving looks like on some hosts
        if st.state not in (DFU_MANIFEST, DFU_MANIFEST_SYNC, DFU_MANIFEST_WAIT_RESET):
            raise DfuseUsbError(f"leave DFU: unexpected {st} (expected dfuMANIFEST)")
        return True

    def close(self) -> None:
        try:
            import usb.util

            usb.util.dispose_resources(self.dev)
        except Exception:  # a device that reset is gone; there is nothing left to release
            pass


def _is_usb_error(exc: Exception) -> bool:
    import usb.core

    return isinstance(exc, usb.core.USBError)


# ---- finding and opening the device

def read_string(dev, index: int) -> str | None:
    """A string descriptor, or None when there is none or it cannot be read (permissions)."""
    import usb.core
    import usb.util

    if not index:
        return None
    try:
        return usb.util.get_string(dev, index)
    except (usb.core.USBError, ValueError, NotImplementedError):
        return None


def find_devices(vid: int, pid: int, backend=None) -> list:
    """Every USB device with this VID:PID. DfuseDeviceError when there is no libusb at all."""
    import usb.core

    try:
        return list(usb.core.find(find_all=True, idVendor=vid, idProduct=pid, backend=backend))
    except usb.core.NoBackendError:
        raise DfuseDeviceError("no libusb backend: install libusb-1.0 (e.g. apt install libusb-1.0-0)") from None
    except usb.core.USBError as exc:
        raise DfuseUsbError(f"listing USB devices: {exc}", _usb_errno(exc)) from None


def _functional_descriptor(cfg) -> tuple[int, int]:
    """(wTransferSize, bcdDFUVersion) from the DFU functional descriptor, which libusb hands out as
    "extra" bytes after the configuration or after an interface (the STM32 ROM puts it after the
    last alt setting)."""
    blobs = [bytes(getattr(cfg, "extra_descriptors", b"") or b"")]
    blobs += [bytes(getattr(intf, "extra_descriptors", b"") or b"") for intf in cfg]
    for blob in blobs:
        at = 0
        while at + 2 <= len(blob):
            length, kind = blob[at], blob[at + 1]
            if length < 2:
                break
            if kind == DFU_FUNCTIONAL_DESCRIPTOR and length >= 7 and at + length <= len(blob):
                transfer_size = blob[at + 5] | (blob[at + 6] << 8)
                version = blob[at + 7] | (blob[at + 8] << 8) if length >= 9 else 0x0100
                return transfer_size, version
            at += length
    raise DfuseDeviceError("the device has no DFU functional descriptor (no transfer size): not a DFU bootloader")


def open_device(dev, serial: str | None, memory_name: str = "Internal Flash") -> DfuseDevice:
    """Claims the DFU interface of dev and selects the alt setting whose memory is memory_name."""
    import usb.core
    import usb.util

    try:
        try:
            cfg = dev.get_active_configuration()
        except usb.core.USBError:
            dev.set_configuration()
            cfg = dev.get_active_configuration()
        dfu_alts = [intf for intf in cfg if (intf.bInterfaceClass, intf.bInterfaceSubClass,
                                             intf.bInterfaceProtocol) == (DFU_CLASS, DFU_SUBCLASS,
                                                                          DFU_MODE_PROTOCOL)]
        if not dfu_alts:
            raise DfuseDeviceError("the device has no DFU-mode interface: is it in its ROM bootloader "
                                   "(BOOT0 high, then reset)?")
        names: list[str] = []
        chosen = layout = None
        for intf in dfu_alts:
            text = read_string(dev, intf.iInterface)
            if text is None:
                continue
            names.append(text)
            if text.startswith("@") and text[1:].split("/")[0].strip() == memory_name:
                chosen = intf
                try:
                    layout = parse_memory_layout(text)
                except ValueError as exc:
                    raise DfuseDeviceError(str(exc)) from None
                break
        if chosen is None:
            found = "; ".join(repr(n) for n in names) or "no readable alt-setting names"
            raise DfuseDeviceError(f"no '@{memory_name}' alt setting on the device ({found}): "
                                   "not an STM32 ROM DfuSe bootloader")
        transfer_size, version = _functional_descriptor(cfg)
        if version != DFUSE_VERSION:
            raise DfuseDeviceError(f"the device speaks DFU 0x{version:04x}, not DfuSe (0x{DFUSE_VERSION:04x}): "
                                   "not an STM32 ROM bootloader")
        if not 0 < transfer_size:
            raise DfuseDeviceError("the device reports a transfer size of 0")
        number = chosen.bInterfaceNumber
        try:
            if dev.is_kernel_driver_active(number):
                dev.detach_kernel_driver(number)
        except NotImplementedError:  # not every backend (or OS) has kernel drivers to detach
            pass
        usb.util.claim_interface(dev, number)
        dev.set_interface_altsetting(interface=number, alternate_setting=chosen.bAlternateSetting)
    except usb.core.USBError as exc:
        if _usb_errno(exc) == errno.EACCES:
            raise DfuseUsbError(f"no permission to open USB device {dev.idVendor:04x}:{dev.idProduct:04x}: "
                                "install the udev rule (README, 'first install via DFU') or run as root",
                                errno.EACCES) from None
        raise DfuseUsbError(f"opening the DFU interface: {exc}", _usb_errno(exc)) from None
    return DfuseDevice(dev, number, chosen.bAlternateSetting, transfer_size, layout, serial)
