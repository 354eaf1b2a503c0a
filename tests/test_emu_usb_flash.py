"""`latpanel flash` over USB on the emulated STM32F4: the bootloader (firmware/ports/stm32f4/boot_main.c)
serves the update messages on its own USB device, CDC-ACM only, "latpanel bootloader" (protocol/SPEC.md
section 6), besides USART1.

In process, through latpanel.emu.usb.EmulatedUsbDevice as a host controller drives it: the application
over CDC, ENTER_BOOTLOADER (its ACK reaches the host before the device leaves the bus), then the
bootloader's device: its descriptors and strings, HELLO over CDC, RESET back into the application.
End to end: `latpanel sim --board stm32f4 --usbip` (a process of its own) and `latpanel flash
--port usbip://...`, which follows the device through both resets, then `latpanel info` on the
application that runs the new image.

Expected values come from SPEC sections 6 and 8 (the product string, the INFO flags, the update
sequence), lp_usb_config.h (CDC's endpoints), the emulated chip's UID and the image files the test
writes, not from the firmware's tables. The emulated chip runs about ten times slower than a real
one: small images (hex256), generous timeouts, nothing timed."""
from __future__ import annotations

import json
import shutil
import struct

import pytest

pytest.importorskip("unicorn")
if shutil.which("arm-none-eabi-gcc") is None:
    pytest.skip("arm-none-eabi-gcc not installed", allow_module_level=True)

from firmware_build import make_firmware  # noqa: E402
from own_ports import ROOT, start_sim  # noqa: E402
from test_emu_usb import HEX256, UsbHost, enumerate_, layout_id, string  # noqa: E402
from test_sim_usbip import cli, stop  # noqa: E402

from latpanel.emu.panel import EmulatedPanel  # noqa: E402
from latpanel.emu.stm32f4.sysmem import DEFAULT_UID  # noqa: E402
from latpanel.flash.image import read_image, write_image  # noqa: E402
from latpanel.protocol.messages import Ack, EnterBootloader, Hello, Info, Reset  # noqa: E402
from latpanel.usbip.backend import DeviceGone  # noqa: E402
from latpanel.usbip.descriptors import CLASS_CDC, CLASS_CDC_DATA, BULK, INTERRUPT, DeviceDescriptor  # noqa: E402

# the numbers from the test vectors (the spec as code)
CONSTANTS = json.loads((ROOT / "protocol" / "vectors" / "constants.json").read_text())
BOOTLOADER_PRESENT = CONSTANTS["update"]["info_flags"]["BOOTLOADER_PRESENT"]
IN_BOOTLOADER = CONSTANTS["update"]["info_flags"]["IN_BOOTLOADER"]
BOOT_VERSION_BCD = 0x0010  # LP_BOOT_VERSION 0.1.0 (lp_boot.h) as bcdDevice 0xMMmp


@pytest.fixture(scope="module")
def built():
    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    return out


def gone_after(host: UsbHost, polls: int = 5000) -> None:
    """Polls until the device leaves the bus (the chip reset)."""
    with pytest.raises(DeviceGone):
        for _ in range(polls):
            host.poll()


def test_the_bootloader_is_a_cdc_device_named_latpanel_bootloader(built):
    panel = EmulatedPanel(HEX256, built / "latpanel-full.bin")
    try:
        app = UsbHost(panel.usb_device(), "cdc")
        enumerate_(app.dev)
        app.send(Hello(host_version=1))
        info = app.until(Info)
        assert info.flags == BOOTLOADER_PRESENT, info  # the application
        app.send(EnterBootloader())
        # the reset waits (bounded) until the host has taken the ACK (links.c's drain); built with
        # LP_STM32_USB_DRAIN_US=1 instead, the device left the bus first and this failed (DeviceGone)
        ack = app.until(Ack)
        assert ack.acked_seq == app.seq - 1
        gone_after(app)
        assert panel.in_bootloader

        dev = panel.usb_device()  # the bootloader's device, new on the bus
        config = enumerate_(dev)
        desc = DeviceDescriptor.parse(dev.device_descriptor())
        assert (desc.id_vendor, desc.id_product) == (0x1209, 0x4C50) and desc.bcd_device == BOOT_VERSION_BCD
        assert string(dev, desc.i_product) == "latpanel bootloader"  # SPEC section 6; no layout id
        assert string(dev, desc.i_serial) == DEFAULT_UID.hex().upper()  # the chip's UID (RM0090 39.1)
        # CDC only: its two interfaces, the notification and the bulk pair; no HID, no vendor
        assert {i.number: i.interface_class for i in config.interfaces} == {0: CLASS_CDC, 1: CLASS_CDC_DATA}
        eps = config.endpoints()
        assert sorted(eps) == [0x02, 0x81, 0x82]
        assert eps[0x81].type == INTERRUPT and eps[0x02].type == eps[0x82].type == BULK

        boot = UsbHost(dev, "cdc")
        boot.send(Hello(host_version=1))
        info = boot.until(Info)
        assert info.flags == BOOTLOADER_PRESENT | IN_BOOTLOADER and info.board_id == 2, info
        assert info.layout_id == layout_id()  # the installed image passes its CRC check
        boot.send(Reset())
        assert boot.until(Ack).acked_seq == boot.seq - 1  # the bootloader drains too
        gone_after(boot)

        again = panel.usb_device()  # the application's device again
        enumerate_(again)
        assert string(again, DeviceDescriptor.parse(again.device_descriptor()).i_product) == \
            f"latpanel hex256 {layout_id():08x}"
        assert not panel.in_bootloader
    finally:
        panel.close()


def test_latpanel_flash_over_usbip_updates_the_emulated_stm32f4(tmp_path, built):
    base = read_image((built / "latpanel.lpfw").read_bytes())
    # Another version, and bytes past the application's end (never read by it) so that a slot
    # sector differs and is erased and written over USB.
    payload = base.payload + bytes(range(256)) * 4
    image = tmp_path / "v0.1.1.lpfw"
    image.write_bytes(write_image(payload, base.board_id, base.layout_id, 0x000101, base.load_address))
    flash_file = tmp_path / "board.flash"
    proc, url = start_sim(HEX256, "--board", "stm32f4", "--image", built / "latpanel-full.bin",
                          "--flash-file", flash_file, "--usbip", "127.0.0.1:0")
    try:
        assert url.startswith("usbip://127.0.0.1:"), url
        before = cli("info", "--port", url, "--json", timeout=600)
        assert before.returncode == 0, before.stderr
        assert json.loads(before.stdout)["info"]["firmware_version"] == base.firmware_version

        done = cli("flash", image, "--port", url, "--json", timeout=1800)
        assert done.returncode == 0, done.stderr
        summary = json.loads(done.stdout)
        assert summary["old_version"] == "0.1.0" and summary["new_version"] == "0.1.1", summary
        # the application's end and the appended bytes lie in the slot's second sector (64 KB from
        # 16 KB into the slot); the first is unchanged and skipped
        assert base.payload_size > 0x4000 and summary["sectors_written"] == 1, summary

        after = cli("info", "--port", url, "--json", timeout=600)
        assert after.returncode == 0, after.stderr
        got = json.loads(after.stdout)
        assert got["mode"] == "application", got
        assert got["info"]["firmware_version"] == 0x000101 and got["info"]["board_id"] == 2
        assert got["info"]["layout_id"] == f"{base.layout_id:08x}"
    finally:
        stop(proc)
    # what the chip's flash holds (the file is its 1 MB from 0x08000000): the new record and payload
    chip = flash_file.read_bytes()
    record = base.load_address - 0x08000000 - 0x4000
    assert chip[record:record + 36] == image.read_bytes()[:36]
    slot = base.load_address - 0x08000000
    assert chip[slot:slot + len(payload)] == payload
    assert struct.unpack_from("<I", chip, slot)[0] == struct.unpack_from("<I", payload, 0)[0]
