"""The STM32F4's memory map is stated once, in firmware/ports/stm32f4/stm32f4_memory.ld (both programs
link against it); the host tools' constants (latpanel.flash.stm32f4_map) and the emulator's
bootloader range are checked against that file here, and the built programs against both."""
from __future__ import annotations

import re
import shutil
import struct

import pytest

from latpanel.emu import panel
from latpanel.flash import dfu, pack, stm32f4_map, update
from latpanel.flash.image import BOARD_STM32F4, read_image
from latpanel.layout.board_budget import STM32F4_MEMORY_LD, _ld_value

REGION = re.compile(r"^\s*(\w+)\s*\([a-z]+\)\s*:\s*ORIGIN\s*=\s*(0x[0-9A-Fa-f]+),\s*LENGTH\s*=\s*([^\n]+?)\s*$", re.M)


def regions() -> dict:
    return {name: (int(origin, 16), _ld_value(length))
            for name, origin, length in REGION.findall(STM32F4_MEMORY_LD.read_text())}


def test_the_host_constants_are_the_linker_scripts():
    r = regions()
    assert (stm32f4_map.BOOT_ADDRESS, stm32f4_map.BOOT_SIZE) == r["BOOT"]
    assert (stm32f4_map.RECORD_ADDRESS, stm32f4_map.RECORD_SIZE) == r["RECORD"]
    assert stm32f4_map.SLOT_ADDRESS == r["APP"][0]
    # sectors 0-3 of RM0090 table 5 are 16 KB: the bootloader whole sectors, then the record sector
    assert r["BOOT"][1] % 0x4000 == 0 and r["RECORD"][1] == 0x4000
    assert r["RECORD"][0] == r["BOOT"][0] + r["BOOT"][1] and r["APP"][0] == r["RECORD"][0] + r["RECORD"][1]
    # every user of the map
    assert update.SLOT_ADDRESS[BOARD_STM32F4] == pack.DEFAULT_LOAD_ADDRESS[BOARD_STM32F4] == r["APP"][0]
    assert (dfu.BOOTLOADER_ADDRESS, dfu.BOOTLOADER_MAX) == r["BOOT"]
    assert dfu.RECORD_ADDRESS == r["RECORD"][0] and dfu.SLOT_START == r["APP"][0]
    assert panel.BOOT_SECTOR_END == r["BOOT"][1]


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_the_built_programs_follow_the_map():
    from firmware_build import make_firmware

    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    r = regions()
    boot_at, boot_size = r["BOOT"]
    record_at, record_size = r["RECORD"]
    full = (out / "latpanel-full.bin").read_bytes()
    boot = (out / "bootloader.bin").read_bytes()
    lpfw = (out / "latpanel.lpfw").read_bytes()
    assert read_image(lpfw).load_address == r["APP"][0]
    assert len(boot) <= boot_size and full[:len(boot)] == boot
    assert full[len(boot):boot_size] == b"\xff" * (boot_size - len(boot))
    assert full[record_at - boot_at:record_at - boot_at + 36] == lpfw[:36]
    assert full[record_at - boot_at + 36:record_at - boot_at + record_size] == b"\xff" * (record_size - 36)
    sp, pc = struct.unpack_from("<II", full, r["APP"][0] - boot_at)
    assert 0x20000000 < sp <= 0x20020000 and r["APP"][0] <= pc - 1 < r["APP"][0] + r["APP"][1]
