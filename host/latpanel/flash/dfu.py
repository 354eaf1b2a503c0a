"""`latpanel flash --dfu`: the first install onto a blank STM32F405/407 through its ROM DfuSe
bootloader (BOOT0 high, reset; USB 0483:df11), over libusb (pyusb).

It writes the three things the chip needs (protocol/SPEC.md section 8): the bootloader at
0x08000000 (sectors 0-1), the payload at the image's load_address (0x0800C000, the application
slot) and, last, the record (the image's 36-byte .lpfw header) at 0x08008000 (sector 2; the map is
stm32f4_memory.ld's, latpanel.flash.stm32f4_map). Every touched
sector is erased first, everything is read back and compared, and only then is the record written:
a chip unplugged at any moment before that has no record, so its bootloader never starts a
half-written application. Then the device leaves DFU and resets into the new bootloader.

    flash_dfu(image_path, bootloader_path, vid, pid, serial, progress, backend=None) -> dict
    add_dfu_arguments(parser)   --dfu --vid --pid --serial --bootloader
"""
from __future__ import annotations

import argparse
import struct
import time
from pathlib import Path

from ..errors import RuntimeFailure, UserError
from . import dfuse, stm32f4_map
from .image import BOARD_STM32F4, MAGIC, read_image, version_text

DEFAULT_VID, DEFAULT_PID = 0x0483, 0xDF11  # STMicroelectronics, "STM32 BOOTLOADER" (DfuSe)

BOOTLOADER_ADDRESS = stm32f4_map.BOOT_ADDRESS  # sectors 0-1
BOOTLOADER_MAX = stm32f4_map.BOOT_SIZE          # 32 KB; sector 2 is the record's
RECORD_ADDRESS = stm32f4_map.RECORD_ADDRESS     # sector 2
SLOT_START = stm32f4_map.SLOT_ADDRESS           # the application slot: the image's load_address
BOOTLOADER_FILE = "bootloader.bin"

# A Cortex-M4 vector table starts with the initial stack pointer (in SRAM or CCM RAM) and the
# reset handler (a Thumb address, odd, inside the code). Checked so that an application binary or
# an .lpfw given as --bootloader is refused before sector 0 is erased.
_RAM_RANGES = ((0x20000000, 0x20020000 + 1), (0x10000000, 0x10010000 + 1))

PROTECTION_HINT = ("read protection is on; remove it with 'STM32_Programmer_CLI -c port=usb1 -ob rdp=0xAA' "
                   "(or dfu-util's 'unprotect' -s modifier), which mass-erases the chip, then reset into DFU "
                   "and run this again")
ENTER_DFU_HINT = "put the board into its ROM bootloader: BOOT0 high (jumper to 3.3 V), then reset or replug"


def default_backend():
    """The pyusb backend to use: None lets pyusb pick libusb1. Tests replace this hook."""
    return None


def add_dfu_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("first install through the STM32 ROM DFU bootloader (USB)")
    group.add_argument("--dfu", action="store_true",
                       help="install bootloader, image and record onto an STM32F4 in its ROM DfuSe "
                            "bootloader (BOOT0 high, reset) over USB instead of --port")
    group.add_argument("--vid", type=_usb_id, default=DEFAULT_VID, metavar="HEX",
                       help="USB vendor id of the DFU device (default 0483)")
    group.add_argument("--pid", type=_usb_id, default=DEFAULT_PID, metavar="HEX",
                       help="USB product id of the DFU device (default df11)")
    group.add_argument("--serial", default=None, metavar="SERIAL",
                       help="the DFU device's USB serial number, required when several are connected")
    group.add_argument("--bootloader", default=None, metavar="PATH",
                       help=f"the bootloader to write at 0x{BOOTLOADER_ADDRESS:08x} "
                            f"(default: {BOOTLOADER_FILE} next to the image)")


def _usb_id(text: str) -> int:
    try:
        value = int(text, 16)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a hex USB id (e.g. 0483)") from None
    if not 0 <= value <= 0xFFFF:
        raise argparse.ArgumentTypeError(f"{text!r} is not a 16-bit USB id")
    return value


# ---- inputs, all checked before the USB bus is touched

def _read_file(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise UserError(f"{what} {path} is a directory") from None
    except OSError as exc:
        raise UserError(f"cannot read {what} {path}: {exc.strerror}") from None


def _check_bootloader(data: bytes, path: Path) -> None:
    if not data:
        raise UserError(f"bootloader {path} is empty")
    if data.startswith(MAGIC):
        raise UserError(f"bootloader {path} is a .lpfw image; the bootloader is the raw {BOOTLOADER_FILE}")
    if len(data) > BOOTLOADER_MAX:
        raise UserError(f"bootloader {path} is {len(data)} bytes; sectors 0-1 hold {BOOTLOADER_MAX} "
                        f"(the record sector follows at 0x{RECORD_ADDRESS:08x})")
    if len(data) < 8:
        raise UserError(f"bootloader {path} is {len(data)} bytes, too short for a vector table")
    stack, reset = struct.unpack_from("<II", data, 0)
    if not any(lo <= stack <= hi for lo, hi in _RAM_RANGES):
        raise UserError(f"{path} does not look like a bootloader: its initial stack pointer 0x{stack:08x} "
                        "is not in RAM")
    if not (reset & 1 and BOOTLOADER_ADDRESS <= reset - 1 < BOOTLOADER_ADDRESS + len(data)):
        raise UserError(f"{path} does not look like a bootloader for 0x{BOOTLOADER_ADDRESS:08x}: its reset vector "
                        f"0x{reset:08x} is not a Thumb address inside it")


def _load_inputs(image_path, bootloader_path):
    image_path = Path(image_path)
    raw = _read_file(image_path, "image")
    image = read_image(raw)
    if image.board_id != BOARD_STM32F4:
        raise UserError(f"{image_path} is an image for board {image.board_id}, not for the STM32F405/407 "
                        f"(board {BOARD_STM32F4}) that --dfu installs")
    if image.load_address != SLOT_START:
        raise UserError(f"{image_path} is linked for 0x{image.load_address:08x}; the application slot "
                        f"starts at 0x{SLOT_START:08x}")
    if image.payload_size == 0:
        raise UserError(f"{image_path} has an empty payload")
    boot_path = Path(bootloader_path) if bootloader_path else image_path.with_name(BOOTLOADER_FILE)
    if not bootloader_path and not boot_path.exists():
        raise UserError(f"bootloader {boot_path} not found (the file next to the image); "
                        "give one with --bootloader PATH")
    boot = _read_file(boot_path, "bootloader")
    _check_bootloader(boot, boot_path)
    return image, image.header, boot


# ---- the device

def _select(vid: int, pid: int, serial: str | None, backend):
    try:
        devices = dfuse.find_devices(vid, pid, backend)
    except dfuse.DfuseError as exc:
        raise RuntimeFailure(str(exc)) from None
    ids = f"{vid:04x}:{pid:04x}"
    found = [(dev, dfuse.read_string(dev, dev.iSerialNumber)) for dev in devices]
    chosen = [(dev, s) for dev, s in found if serial is None or s == serial]
    if not chosen:
        if serial is not None and found:
            others = ", ".join(s or "(unreadable)" for _, s in found)
            raise RuntimeFailure(f"no USB DFU device {ids} with serial {serial} (connected: {others})")
        raise RuntimeFailure(f"no USB DFU device {ids}{f' with serial {serial}' if serial else ''} found; "
                             f"{ENTER_DFU_HINT}")
    if len(chosen) > 1:
        serials = ", ".join(s or "(unreadable: permissions?)" for _, s in chosen)
        raise UserError(f"{len(chosen)} USB DFU devices {ids} are connected (serials {serials}); "
                        "choose one with --serial")
    return chosen[0]


def _plan(layout: dfuse.MemoryLayout, regions):
    """The sectors each region touches; UserError when a region does not fit the chip's flash or
    two regions would share a sector (erasing one would erase the other)."""
    plan, owner = [], {}
    for name, address, data in regions:
        try:
            sectors = layout.covering(address, len(data))
        except ValueError:
            raise UserError(f"the {name} ({len(data)} bytes at 0x{address:08x}) does not fit this chip's flash "
                            f"({layout.describe()})") from None
        for sector in sectors:
            if not (sector.erasable and sector.writable and sector.readable):
                raise UserError(f"the {name} needs sector 0x{sector.address:08x}, which the device reports as not "
                                "readable, erasable and writable")
            if sector.address in owner:
                raise UserError(f"the {name} and the {owner[sector.address]} would share the sector at "
                                f"0x{sector.address:08x}")
            owner[sector.address] = name
        plan.append((name, address, data, sectors))
    return plan


def _compare(name: str, address: int, wanted: bytes, got: bytes) -> None:
    if got == wanted:
        return
    at = next(i for i in range(len(wanted)) if i >= len(got) or got[i] != wanted[i])
    seen = f"0x{got[at]:02x}" if at < len(got) else "nothing"
    consequence = ("the record does not read back, the chip will not start this image" if name == "record" else
                   "no record was written, so the chip will not start this image")
    raise RuntimeFailure(f"verify failed: the {name} at 0x{address + at:08x} reads back {seen}, "
                         f"wrote 0x{wanted[at]:02x}; {consequence}")


def flash_dfu(image_path, bootloader_path, vid, pid, serial, progress, backend=None) -> dict:
    """Installs bootloader, image and record; returns a summary. UserError (exit 2) for bad input
    and ambiguous devices, RuntimeFailure (exit 1) for everything that fails on the device."""
    started = time.monotonic()
    vid = DEFAULT_VID if vid is None else vid
    pid = DEFAULT_PID if pid is None else pid
    image, record, boot = _load_inputs(image_path, bootloader_path)
    if backend is None:
        backend = default_backend()
    dev, dev_serial = _select(vid, pid, serial, backend)
    try:
        device = dfuse.open_device(dev, dev_serial)
    except dfuse.DfuseError as exc:
        raise RuntimeFailure(str(exc)) from None
    try:
        # The record sector is erased first: from then on the chip has no bootable image until
        # the record is written, whatever else a power cut leaves behind.
        plan = _plan(device.layout, [("record", RECORD_ADDRESS, record),
                                     ("bootloader", BOOTLOADER_ADDRESS, boot),
                                     ("payload", SLOT_START, image.payload)])
        erased = [s for _, _, _, sectors in plan for s in sectors]
        written = len(record) + len(boot) + image.payload_size
        total = sum(s.size for s in erased) + 2 * written
        done = 0

        def step(n: int) -> None:
            nonlocal done
            done += n
            if progress:
                progress(done, total)

        if progress:
            progress(0, total)
        left = _run(device, plan, erased, step)
        layout = device.layout
    finally:
        device.close()
    version = version_text(image.firmware_version)
    return {"method": "dfu", "serial": dev_serial, "board": image.board_id, "bytes_written": written,
            "sectors_erased": len(erased), "erased_bytes": sum(s.size for s in erased),
            "seconds": round(time.monotonic() - started, 3), "version": version,
            "firmware_version": image.firmware_version, "layout_id": image.layout_id,
            "bootloader_bytes": len(boot), "payload_bytes": image.payload_size, "left_dfu": left,
            # the names `latpanel flash` uses for an update over the link, so one summary line fits both
            "old_version": None, "new_version": version, "sectors_written": len(erased),
            "sectors_total": len(layout.sectors), "sectors_skipped": 0}


def _run(device: dfuse.DfuseDevice, plan, erased, step) -> bool:
    """Erase, write, verify, record, leave; True when the device acknowledged leaving DFU."""
    try:
        device.ensure_idle()
        for index, sector in enumerate(erased):
            try:
                device.erase_sector(sector.address)
            except dfuse.DfuseStatusError as exc:
                if index == 0 and exc.status in (dfuse.ERR_TARGET, dfuse.ERR_VENDOR):
                    raise RuntimeFailure(PROTECTION_HINT) from None
                raise
            step(sector.size)
        regions = {name: (address, data) for name, address, data, _ in plan}
        for name in ("bootloader", "payload"):
            address, data = regions[name]
            device.download(address, data, step)
        for name in ("bootloader", "payload"):
            address, data = regions[name]
            _compare(name, address, data, device.upload(address, len(data), step))
        address, data = regions["record"]
        device.download(address, data, step)
        _compare("record", address, data, device.upload(address, len(data), step))
    except dfuse.DfuseError as exc:
        raise RuntimeFailure(f"DFU: {exc}") from None
    try:
        return device.leave(BOOTLOADER_ADDRESS)
    except dfuse.DfuseError as exc:
        raise RuntimeFailure(f"DFU: installed and verified, but leaving DFU failed ({exc}); "
                             "set BOOT0 low and reset the board to start it") from None

