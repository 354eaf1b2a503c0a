"""Firmware updates of the emulated STM32F405 (latpanel.emu): `latpanel flash` over a sim:// port
writes a new image through the real bootloader's flash.c into the modelled flash, the board boots
it and reports the new version; and power cuts at random emulated instants of an update leave a
board that comes up every time.

What a power cut is (the flash it leaves, the instants drawn over a recorded update) is
latpanel.emu.power_cut's; the cuts fall before, in and after the window in which the board has no
bootable image, and the test checks that both outcomes occurred. bench/emu_power_cuts.py cuts 100
times and recovers every survivor.

Expected values come from the image files (read by latpanel.flash.image, the payload as written by
the build) and the protocol spec (INFO flags), not from the emulator."""
from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("unicorn")
if shutil.which("arm-none-eabi-gcc") is None:
    pytest.skip("arm-none-eabi-gcc not installed", allow_module_level=True)

from firmware_build import make_firmware  # noqa: E402

from latpanel.emu.power_cut import info_at_power_up, newer_image, random_cuts, record_update, sim_url  # noqa: E402
from latpanel.flash.image import read_image, version_text  # noqa: E402
from latpanel.protocol.constants import InfoFlag  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "hw_layouts" / "hex256.json"
CUTS = int(os.environ.get("LATPANEL_EMU_POWER_CUTS", "20"))  # bench/emu_power_cuts.py: 100
SLOT_OFFSET = 0xC000  # the application slot at 0x0800C000 (protocol/SPEC.md section 8)


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    """The built board (latpanel-full.bin, version v) and a newer image (v + 1) whose payload has
    12 KB more: sectors past the first one differ, so the bootloader really writes."""
    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    built = read_image((out / "latpanel.lpfw").read_bytes())
    newer = tmp_path_factory.mktemp("images") / "newer.lpfw"
    newer.write_bytes(newer_image(built))
    payload = read_image(newer.read_bytes()).payload
    assert len(payload) == len(built.payload) + 12 * 1024 and payload.startswith(bytes(built.payload))
    return {"full": out / "latpanel-full.bin", "old": built.firmware_version, "new": built.firmware_version + 1,
            "newer": newer, "payload": payload}


def flash_cli(port: str, image: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "latpanel", "flash", "--port", port, "--json", str(image)],
                          capture_output=True, text=True, timeout=600)


def test_latpanel_flash_writes_the_image_through_the_bootloader_and_the_board_runs_it(images, tmp_path):
    flash_file = tmp_path / "flash.bin"
    r = flash_cli(sim_url(LAYOUT, flash_file, images["full"]), images["newer"])
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert (summary["old_version"], summary["new_version"]) == (version_text(images["old"]),
                                                                version_text(images["new"]))
    assert summary["sectors_written"] >= 1 and summary["bytes_written"] > 0
    # the flash file is the chip's flash: the slot holds the new payload, byte for byte
    data = flash_file.read_bytes()
    payload = images["payload"]
    assert data[SLOT_OFFSET:SLOT_OFFSET + len(payload)] == payload
    # and a board powered up on it starts the new application (not the bootloader)
    info = info_at_power_up(flash_file, LAYOUT)
    assert not info.flags & InfoFlag.IN_BOOTLOADER and info.firmware_version == images["new"]


def test_power_cuts_at_random_emulated_instants_of_an_update_always_come_up(images, tmp_path):
    update = record_update(LAYOUT, tmp_path / "recorded.bin", images["newer"], board_image=images["full"])
    assert update.summary["new_version"] == version_text(images["new"]) and update.operations
    outcomes: dict[str, list[Path]] = {"bootloader": [], "application": []}
    for k, (t, flash) in enumerate(random_cuts(update, CUTS, random.Random(1913))):
        snapshot = tmp_path / f"cut{k}.bin"
        snapshot.write_bytes(flash)
        info = info_at_power_up(snapshot, LAYOUT)
        if info.flags & InfoFlag.IN_BOOTLOADER:
            outcomes["bootloader"].append(snapshot)
        else:
            assert info.firmware_version in (images["old"], images["new"]), \
                f"cut {k} at {t} ps: the application reports version {info.firmware_version:#x}"
            outcomes["application"].append(snapshot)
    assert outcomes["bootloader"] and outcomes["application"], \
        f"the cuts fell on one side only: {({k: len(v) for k, v in outcomes.items()})}"
    # recovering: an update on the board as each outcome left it completes (the first of each)
    for snapshot in (outcomes["bootloader"][0], outcomes["application"][0]):
        r = flash_cli(sim_url(LAYOUT, snapshot), images["newer"])
        assert r.returncode == 0, f"{snapshot.name}: {r.stderr}"
        info = info_at_power_up(snapshot, LAYOUT)
        assert not info.flags & InfoFlag.IN_BOOTLOADER and info.firmware_version == images["new"]
