"""A software model of the STM32F405/407 ROM DfuSe bootloader, at pyusb's backend boundary.

`DfuseModelBackend` implements usb.backend.IBackend, so `usb.core.find(backend=model)` and all of
pyusb above the backend (Device, Configuration, Interface, get_string, claim, alt settings, control
transfers) run for real against it. Each `ModelChip` is one board in DFU mode:

- 1 MB internal flash at 0x08000000 with the F4 sector map (4 x 16 KB, 64 KB, 7 x 128 KB) as the
  ROM's alt-setting string describes it; NOR semantics: programming only clears bits, an erase
  sets a whole sector to 0xFF; blank means all 0xFF.
- the DFU 1.1 state machine with ST's DfuSe commands (set address 0x21, erase page 0x41 and mass
  erase, read unprotect 0x92, get commands), wBlockNum >= 2 addressing (pointer + (n - 2) x
  wTransferSize), UPLOAD, GETSTATUS/GETSTATE/CLRSTATUS/ABORT; commands execute on the GETSTATUS
  after their DNLOAD, which answers dfuDNBUSY with a bwPollTimeout; a GETSTATUS before that time
  has passed (on the model's virtual clock, advanced by `advance`) is recorded as a violation.
- leaving DFU (zero-length DNLOAD, GETSTATUS -> dfuMANIFEST) resets the chip: it vanishes from
  the bus and records where it jumped.
- read protection (RDP level 1): every memory command fails with errVENDOR; 0x92 clears it with a
  mass erase and a reset.
- faults for tests: `stall_on_block` (the n-th data DNLOAD, counting from 0, stalls),
  `corrupt_address` (that byte programs with bit 0 flipped, and the ROM reports OK).

Anything a host does that the DFU spec or AN3156 forbids stalls like the real device
(dfuERROR/errSTALLEDPKT) and is appended to `chip.violations`, which tests assert empty.
"""
from __future__ import annotations

import array
import errno

import usb.backend
import usb.core

FLASH_BASE = 0x08000000
SECTOR_SIZES = [16 * 1024] * 4 + [64 * 1024] + [128 * 1024] * 7
FLASH_SIZE = sum(SECTOR_SIZES)  # 1 MB
TRANSFER_SIZE = 2048
ALT_STRINGS = ["@Internal Flash  /0x08000000/04*016Kg,01*064Kg,07*128Kg",
               "@Option Bytes  /0x1FFFC000/01*016 e",
               "@OTP Memory /0x1FFF7800/01*512 e,01*016 e",
               "@Device Feature/0xFFFF0000/01*004 e"]

IDLE, DNLOAD_SYNC, DNBUSY, DNLOAD_IDLE = 2, 3, 4, 5
MANIFEST_SYNC, MANIFEST, UPLOAD_IDLE, ERROR = 6, 7, 9, 10
OK, ERR_TARGET, ERR_ADDRESS, ERR_VENDOR, ERR_STALLEDPKT = 0, 1, 8, 11, 15
_REQUEST_NAMES = {0: "DETACH", 1: "DNLOAD", 2: "UPLOAD", 3: "GETSTATUS", 4: "CLRSTATUS", 5: "GETSTATE", 6: "ABORT"}


def _usb_error(code: int, text: str, errno_: int) -> usb.core.USBError:
    return usb.core.USBError(text, code, errno_)


def _stall() -> usb.core.USBError:
    return _usb_error(-9, "Pipe error", errno.EPIPE)


def _gone() -> usb.core.USBError:
    return _usb_error(-4, "No such device (it may have been disconnected)", errno.ENODEV)


class _Desc:
    """A descriptor as backends hand them to pyusb: fields as attributes."""

    def __init__(self, **fields) -> None:
        self.__dict__.update(fields)


def sector_start(address: int) -> int | None:
    at = FLASH_BASE
    for size in SECTOR_SIZES:
        if at <= address < at + size:
            return at
        at += size
    return None


def sector_size(start: int) -> int:
    at = FLASH_BASE
    for size in SECTOR_SIZES:
        if at == start:
            return size
        at += size
    raise AssertionError(hex(start))


class ModelChip:
    def __init__(self, serial: str = "336F38773138", protected: bool = False, bus: int = 1, address: int = 5,
                 stall_on_block: int | None = None, corrupt_address: int | None = None,
                 alt_strings: list[str] | None = None, transfer_size: int = TRANSFER_SIZE) -> None:
        self.serial = serial
        self.flash = bytearray(b"\xff" * FLASH_SIZE)
        self.protected = protected
        self.bus, self.usb_address = bus, address
        self.stall_on_block = stall_on_block
        self.corrupt_address = corrupt_address
        self.alt_strings = alt_strings or list(ALT_STRINGS)
        self.transfer_size = transfer_size
        self.state, self.status = IDLE, OK
        self.pointer = FLASH_BASE
        self.pending = None          # the DNLOAD that the next GETSTATUS executes
        self.result = OK             # its outcome, reported once dfuDNBUSY is over
        self.busy_until = 0.0
        self.clock = 0.0             # virtual seconds; the host sleeps through advance()
        self.data_blocks = 0         # data DNLOADs seen, for stall_on_block
        self.log: list[tuple] = []   # ("erase", addr, size) ("write", addr, n) ("read", addr, n) ("leave", addr) ...
        self.violations: list[str] = []
        self.requests: list[tuple] = []  # every DFU class request: (name, wValue, payload or wLength)
        self.gone = False            # reset away after leaving DFU (or after read unprotect)
        self.jumped_to: int | None = None
        self.opened = 0
        self.claimed: set[int] = set()
        self.alt = 0

    # -- inspection helpers for tests

    def read(self, address: int, length: int) -> bytes:
        return bytes(self.flash[address - FLASH_BASE:address - FLASH_BASE + length])

    def writes(self) -> list[tuple]:
        return [entry for entry in self.log if entry[0] == "write"]

    # -- the bus

    def advance(self, seconds: float) -> None:
        self.clock += seconds

    def _fail(self, why: str) -> usb.core.USBError:
        """A request the device refuses: a stall, and dfuERROR, as the DFU spec says."""
        self.violations.append(why)
        self.state, self.status = ERROR, ERR_STALLEDPKT
        return _stall()

    def control(self, request_type: int, request: int, value: int, index: int, data: array.array) -> int:
        if self.gone:
            raise _gone()
        if request_type == 0x80 and request == 6:  # GET_DESCRIPTOR (standard, device)
            return self._get_descriptor(value, index, data)
        if request_type & 0x60 != 0x20 or request_type & 0x1F != 1:
            raise self._fail(f"unsupported request type 0x{request_type:02x} request {request}")
        if index != 0:
            raise self._fail(f"DFU request to interface {index}")
        if 0 not in self.claimed:
            self.violations.append("DFU request on an unclaimed interface")
        incoming = request_type & 0x80
        self.requests.append((_REQUEST_NAMES.get(request, str(request)), value,
                              len(data) if incoming else bytes(data)))
        if request == 3 and incoming:
            return self._fill(data, self._get_status())
        if request == 5 and incoming:
            return self._fill(data, bytes([self.state]))
        if request == 4 and not incoming:
            if self.state != ERROR:
                raise self._fail(f"CLRSTATUS in state {self.state}")
            self.state, self.status = IDLE, OK
            return 0
        if request == 6 and not incoming:
            if self.state not in (IDLE, DNLOAD_SYNC, DNLOAD_IDLE, MANIFEST_SYNC, UPLOAD_IDLE):
                raise self._fail(f"ABORT in state {self.state}")
            self.state, self.status, self.pending = IDLE, OK, None
            return 0
        if request == 1 and not incoming:
            return self._dnload(value, bytes(data))
        if request == 2 and incoming:
            return self._upload(value, data)
        raise self._fail(f"DFU request {request} (direction 0x{incoming:02x})")

    @staticmethod
    def _fill(buffer: array.array, payload: bytes) -> int:
        n = min(len(buffer), len(payload))
        buffer[:n] = array.array("B", payload[:n])
        return n

    def _get_descriptor(self, value: int, index: int, data: array.array) -> int:
        kind, number = value >> 8, value & 0xFF
        if kind != 3:
            raise self._fail(f"GET_DESCRIPTOR type {kind} over the control pipe (the backend serves those)")
        if number == 0:
            payload = bytes([4, 3, 0x09, 0x04])
        else:
            strings = {1: "STMicroelectronics", 2: "STM32  BOOTLOADER", 3: self.serial}
            strings.update({4 + i: s for i, s in enumerate(self.alt_strings)})
            if number not in strings:
                raise _stall()
            if index != 0x0409:
                raise _stall()
            text = strings[number].encode("utf-16-le")
            payload = bytes([2 + len(text), 3]) + text
        return self._fill(data, payload)

    # -- DFU

    def _get_status(self) -> bytes:
        poll = 0
        if self.state == DNLOAD_SYNC:
            poll_ms, self.result = self._execute(self.pending)
            self.pending = None
            self.state = DNBUSY
            self.busy_until = self.clock + poll_ms / 1000
            poll = poll_ms
        elif self.state == DNBUSY:
            if self.clock + 1e-9 < self.busy_until:
                self.violations.append("GETSTATUS before bwPollTimeout had passed")
                poll = max(1, int((self.busy_until - self.clock) * 1000))
            elif self.result == OK:
                self.state = DNLOAD_IDLE
            else:
                self.state, self.status = ERROR, self.result
        elif self.state == MANIFEST_SYNC:
            self.state = MANIFEST
            self.log.append(("leave", self.pointer))
            reply = bytes([self.status, 10, 0, 0, self.state, 0])
            self._reset(jump=self.pointer)
            return reply
        return bytes([self.status, poll & 0xFF, (poll >> 8) & 0xFF, (poll >> 16) & 0xFF, self.state, 0])

    def _reset(self, jump: int | None) -> None:
        self.gone = True
        self.jumped_to = jump

    def _dnload(self, block: int, data: bytes) -> int:
        if self.state not in (IDLE, DNLOAD_IDLE):
            raise self._fail(f"DNLOAD in state {self.state}")
        if len(data) > self.transfer_size:
            raise self._fail(f"DNLOAD of {len(data)} bytes, wTransferSize is {self.transfer_size}")
        if not data:
            if self.state != DNLOAD_IDLE:
                raise self._fail("zero-length DNLOAD in dfuIDLE")
            self.state = MANIFEST_SYNC
            return 0
        if block == 1:
            raise self._fail("DNLOAD with wBlockNum 1 (reserved by DfuSe)")
        if block >= 2:
            if block > 2 and len(data) != self.transfer_size:
                self.violations.append(f"block {block} of {len(data)} bytes: its address is ambiguous")
            if self.stall_on_block is not None and self.data_blocks == self.stall_on_block:
                self.data_blocks += 1
                self.state, self.status = ERROR, ERR_STALLEDPKT
                raise _stall()
            self.data_blocks += 1
            self.pending = ("write", self.pointer + (block - 2) * self.transfer_size, data)
        else:
            self.pending = ("command", data)
        self.state = DNLOAD_SYNC
        return len(data)

    def _execute(self, pending) -> tuple[int, int]:
        """(bwPollTimeout ms, status) of a DNLOAD; the flash changes here."""
        if pending[0] == "write":
            _, address, data = pending
            if self.protected:
                return 1, ERR_VENDOR
            if self.alt != 0:
                return 1, ERR_TARGET
            offset = address - FLASH_BASE
            if offset < 0 or offset + len(data) > FLASH_SIZE:
                return 1, ERR_ADDRESS
            for i, byte in enumerate(data):
                self.flash[offset + i] &= byte
                if address + i == self.corrupt_address:  # a cell with bit 0 flipped
                    self.flash[offset + i] ^= 0x01
            self.log.append(("write", address, len(data)))
            return 1 + len(data) * 16 // 1000, OK  # ~16 us a byte (x8 programming)
        data = pending[1]
        command = data[0]
        if command == 0x21 and len(data) == 5:
            if self.protected:
                return 1, ERR_VENDOR
            address = int.from_bytes(data[1:5], "little")
            self.pointer = address
            self.log.append(("set_address", address))
            return 1, OK
        if command == 0x41 and len(data) == 5:
            if self.protected:
                return 1, ERR_VENDOR
            address = int.from_bytes(data[1:5], "little")
            start = sector_start(address)
            if start is None:
                return 1, ERR_TARGET
            size = sector_size(start)
            self.flash[start - FLASH_BASE:start - FLASH_BASE + size] = b"\xff" * size
            self.log.append(("erase", start, size))
            return size // 1024 * 12, OK  # ~12 ms per KB: 128 KB about 1.5 s
        if command == 0x41 and len(data) == 1:
            if self.protected:
                return 1, ERR_VENDOR
            self.flash[:] = b"\xff" * FLASH_SIZE
            self.log.append(("mass_erase",))
            return 16000, OK
        if command == 0x92 and len(data) == 1:
            self.flash[:] = b"\xff" * FLASH_SIZE
            self.protected = False
            self.log.append(("unprotect",))
            self._reset(jump=None)
            return 16000, OK
        self.violations.append(f"unknown DfuSe command {data.hex()}")
        return 1, ERR_TARGET

    def _upload(self, block: int, data: array.array) -> int:
        if self.state not in (IDLE, UPLOAD_IDLE):
            raise self._fail(f"UPLOAD in state {self.state}")
        length = len(data)
        if length > self.transfer_size:
            raise self._fail(f"UPLOAD of {length} bytes, wTransferSize is {self.transfer_size}")
        if block == 0:
            self.state = UPLOAD_IDLE
            return self._fill(data, bytes([0x00, 0x21, 0x41, 0x92]))
        if block == 1:
            raise self._fail("UPLOAD with wBlockNum 1")
        if self.protected:
            self.state, self.status = ERROR, ERR_VENDOR
            raise _stall()
        if block > 2 and length != self.transfer_size:
            self.violations.append(f"upload block {block} of {length} bytes: its address is ambiguous")
        address = self.pointer + (block - 2) * self.transfer_size
        offset = address - FLASH_BASE
        if offset < 0 or offset + length > FLASH_SIZE:
            raise self._fail(f"UPLOAD outside the flash at 0x{address:08x}")
        self.log.append(("read", address, length))
        # A short frame ends the upload (DFU 1.1): the state goes back to dfuIDLE.
        self.state = UPLOAD_IDLE if length == self.transfer_size else IDLE
        return self._fill(data, bytes(self.flash[offset:offset + length]))

    # -- descriptors

    def device_descriptor(self) -> _Desc:
        return _Desc(bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
                     bDeviceProtocol=0, bMaxPacketSize0=64, idVendor=0x0483, idProduct=0xDF11, bcdDevice=0x2200,
                     iManufacturer=1, iProduct=2, iSerialNumber=3, bNumConfigurations=1, bus=self.bus,
                     address=self.usb_address, port_number=1, port_numbers=(1,), speed=2)

    def functional_descriptor(self) -> list[int]:
        # bmAttributes 0x0B: canDnload, canUpload, willDetach; wDetachTimeOut 255; bcdDFUVersion 1.1a.
        ts = self.transfer_size
        return [9, 0x21, 0x0B, 0xFF, 0x00, ts & 0xFF, ts >> 8, 0x1A, 0x01]

    def interface_descriptor(self, alt: int) -> _Desc:
        last = alt == len(self.alt_strings) - 1
        return _Desc(bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=alt, bNumEndpoints=0,
                     bInterfaceClass=0xFE, bInterfaceSubClass=1, bInterfaceProtocol=2, iInterface=4 + alt,
                     extra_descriptors=self.functional_descriptor() if last else [])

    def configuration_descriptor(self) -> _Desc:
        total = 9 + 9 * len(self.alt_strings) + 9
        return _Desc(bLength=9, bDescriptorType=2, wTotalLength=total, bNumInterfaces=1, bConfigurationValue=1,
                     iConfiguration=0, bmAttributes=0xC0, bMaxPower=50, extra_descriptors=[])


class _Handle:
    def __init__(self, chip: ModelChip) -> None:
        self.chip = chip


class DfuseModelBackend(usb.backend.IBackend):
    """pyusb backend over ModelChips (libusb1-shaped: the same descriptor fields and errors)."""

    def __init__(self, *chips: ModelChip) -> None:
        super().__init__()
        self.chips = list(chips)
        self.calls = 0  # every backend call: a test that expects nothing sent checks it stays 0

    def advance(self, seconds: float) -> None:
        """The host's sleep: every chip's virtual clock moves on."""
        for chip in self.chips:
            chip.advance(seconds)

    def enumerate_devices(self):
        self.calls += 1
        return [chip for chip in self.chips if not chip.gone]

    def get_parent(self, dev):
        return None

    def get_device_descriptor(self, dev: ModelChip):
        return dev.device_descriptor()

    def get_configuration_descriptor(self, dev: ModelChip, config: int):
        if config != 0:
            raise IndexError(f"Invalid configuration index {config}")
        return dev.configuration_descriptor()

    def get_interface_descriptor(self, dev: ModelChip, intf: int, alt: int, config: int):
        if config != 0:
            raise IndexError(f"Invalid configuration index {config}")
        if intf != 0:
            raise IndexError(f"Invalid interface index {intf}")
        if alt >= len(dev.alt_strings):
            raise IndexError(f"Invalid alternate setting index {alt}")
        return dev.interface_descriptor(alt)

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        raise IndexError(f"Invalid endpoint index {ep}")  # DFU uses the control pipe only

    def open_device(self, dev: ModelChip):
        if dev.gone:
            raise _gone()
        dev.opened += 1
        return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        dev_handle.chip.opened -= 1

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        if dev_handle.chip.gone:
            raise _gone()
        if config_value != 1:
            raise _usb_error(-2, "Invalid parameter", errno.EINVAL)

    def get_configuration(self, dev_handle: _Handle) -> int:
        if dev_handle.chip.gone:
            raise _gone()
        return 1

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        chip = dev_handle.chip
        if chip.gone:
            raise _gone()
        if intf != 0 or altsetting >= len(chip.alt_strings):
            raise _usb_error(-5, "Entity not found", errno.ENOENT)
        chip.alt = altsetting

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        if intf != 0:
            raise _usb_error(-5, "Entity not found", errno.ENOENT)
        dev_handle.chip.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        dev_handle.chip.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        return False

    def detach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        raise _usb_error(-5, "Entity not found", errno.ENOENT)

    def ctrl_transfer(self, dev_handle: _Handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        self.calls += 1
        return dev_handle.chip.control(bmRequestType, bRequest, wValue, wIndex, data)
