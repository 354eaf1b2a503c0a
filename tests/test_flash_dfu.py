"""`latpanel flash --dfu` against a software model of the STM32F4 ROM DfuSe bootloader at pyusb's
backend boundary (tests/dfuse_model.py): pyusb itself runs for real; only the chip is modelled.
Nothing here has touched a real chip."""
from __future__ import annotations

import argparse
import random
import struct
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from dfuse_model import FLASH_BASE, FLASH_SIZE, ERROR, DNLOAD_IDLE, DfuseModelBackend, ModelChip  # noqa: E402

from latpanel.errors import RuntimeFailure, UserError  # noqa: E402
from latpanel.flash import dfu, dfuse  # noqa: E402
from latpanel.flash.image import write_image  # noqa: E402

BOOT, RECORD, SLOT = 0x08000000, 0x08008000, 0x0800C000
VID, PID = 0x0483, 0xDF11


@pytest.fixture(autouse=True)
def virtual_time(monkeypatch):
    """The host's waits (bwPollTimeout) advance the model's clock instead of sleeping: the tests
    never wait, and the model still sees whether the host waited long enough."""
    backends: list[DfuseModelBackend] = []

    def sleep(seconds: float) -> None:
        for backend in backends:
            backend.advance(seconds)

    monkeypatch.setattr(dfuse, "sleep", sleep)
    return backends


@pytest.fixture
def make_backend(virtual_time):
    def make(*chips: ModelChip) -> DfuseModelBackend:
        backend = DfuseModelBackend(*chips)
        virtual_time.append(backend)
        return backend
    return make


def fake_bootloader(size: int = 5000, seed: int = 2) -> bytes:
    """A vector table (stack in SRAM, Thumb reset handler inside the blob) and noise."""
    return struct.pack("<II", 0x20020000, BOOT + 0x101) + random.Random(seed).randbytes(size - 8)


def make_files(tmp_path: Path, payload_size: int = 70000, board: int = 2, load_address: int = SLOT,
               boot: bytes | None = None, seed: int = 1):
    payload = random.Random(seed).randbytes(payload_size)
    image = write_image(payload, board, 0x5A17C0DE, 0x00010203, load_address)
    image_path = tmp_path / "latpanel.lpfw"
    image_path.write_bytes(image)
    boot = fake_bootloader() if boot is None else boot
    (tmp_path / "bootloader.bin").write_bytes(boot)
    return image_path, image, payload, boot


def install(image_path, backend, serial=None, bootloader=None, progress=None):
    return dfu.flash_dfu(image_path, bootloader, VID, PID, serial, progress, backend=backend)


def expected_flash(boot: bytes, record: bytes, payload: bytes, before: bytes | None = None,
                   erased=()) -> bytes:
    flash = bytearray(before if before is not None else b"\xff" * FLASH_SIZE)
    for start, size in erased:
        flash[start - FLASH_BASE:start - FLASH_BASE + size] = b"\xff" * size
    for address, data in ((BOOT, boot), (RECORD, record), (SLOT, payload)):
        flash[address - FLASH_BASE:address - FLASH_BASE + len(data)] = data
    return bytes(flash)


# ---- a good install

def test_install_onto_a_blank_chip_writes_bootloader_record_and_payload_and_nothing_else(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path)
    chip = ModelChip()
    backend = make_backend(chip)
    seen = []
    summary = install(image_path, backend, progress=lambda done, total: seen.append((done, total)))

    assert chip.flash == expected_flash(boot, image[:36], payload)
    assert chip.violations == []
    # exactly the touched sectors, the record's first
    erases = [(e[1], e[2]) for e in chip.log if e[0] == "erase"]
    assert erases == [(RECORD, 0x4000), (BOOT, 0x4000), (0x0800C000, 0x4000), (0x08010000, 0x10000)]
    # the record is written last, after everything else was written and read back
    log = chip.log
    record_write = next(i for i, e in enumerate(log) if e[0] == "write" and e[1] == RECORD)
    assert all(e[0] != "write" for e in log[record_write + 1:])
    reads_before = [e for e in log[:record_write] if e[0] == "read"]
    assert sum(n for _, a, n in reads_before if BOOT <= a < BOOT + len(boot)) == len(boot)
    assert sum(n for _, a, n in reads_before if SLOT <= a < SLOT + len(payload)) == len(payload)
    # then it leaves DFU at the bootloader and resets off the bus
    assert log[-1] == ("leave", BOOT)
    assert chip.gone and chip.jumped_to == BOOT
    assert list(backend.enumerate_devices()) == []

    assert summary["serial"] == chip.serial
    assert summary["bytes_written"] == len(boot) + 36 + len(payload)
    assert summary["sectors_erased"] == 4
    assert summary["version"] == "1.2.3" and summary["layout_id"] == 0x5A17C0DE
    assert seen[-1][0] == seen[-1][1] == 3 * 0x4000 + 0x10000 + 2 * summary["bytes_written"]
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_sectors_the_install_does_not_touch_keep_their_contents(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path, payload_size=20000)
    chip = ModelChip()
    chip.flash[:] = random.Random(9).randbytes(FLASH_SIZE)  # an old application everywhere
    before = bytes(chip.flash)
    install(image_path, make_backend(chip))
    touched = [(BOOT, 0x4000), (RECORD, 0x4000), (0x0800C000, 0x4000), (0x08010000, 0x10000)]
    assert chip.flash == expected_flash(boot, image[:36], payload, before, touched)


def test_blocks_follow_the_devices_transfer_size(tmp_path, make_backend):
    # 1024-byte transfers: a host that sent 2048-byte blocks would be stalled; an odd payload size
    # leaves a short tail, which must not be sent with an ambiguous block number
    image_path, image, payload, boot = make_files(tmp_path, payload_size=3 * 1024 + 17)
    chip = ModelChip(transfer_size=1024)
    install(image_path, make_backend(chip))
    assert chip.violations == []
    assert chip.flash == expected_flash(boot, image[:36], payload)
    assert max(n for kind, _, n in chip.writes()) == 1024


def test_a_device_left_in_dfu_error_or_mid_download_is_recovered_first(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path, payload_size=5000)
    left_in_error, left_mid_download = ModelChip(serial="A"), ModelChip(serial="B")
    left_in_error.state, left_in_error.status = ERROR, 10
    left_mid_download.state = DNLOAD_IDLE
    for chip in (left_in_error, left_mid_download):
        install(image_path, make_backend(chip))
        assert chip.violations == []
        assert chip.flash == expected_flash(boot, image[:36], payload)


def test_the_real_bootloader_and_image(tmp_path, make_backend):
    from firmware_build import make_firmware

    out, _ = make_firmware("stm32f4", "hw_layouts/hex256.json")
    boot = (out / "bootloader.bin").read_bytes()
    image_path, image, payload, _ = make_files(tmp_path, boot=boot)
    chip = ModelChip()
    install(image_path, make_backend(chip))
    assert chip.flash == expected_flash(boot, image[:36], payload)


# ---- failures on the device: exit 1, and never a record

def test_verify_catches_a_byte_that_programs_wrong(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path)
    bad = SLOT + 40000
    chip = ModelChip(corrupt_address=bad)
    with pytest.raises(RuntimeFailure, match=f"verify failed: the payload at 0x{bad:08x}") as err:
        install(image_path, make_backend(chip))
    assert err.value.exit_status == 1
    assert chip.read(RECORD, 0x4000) == b"\xff" * 0x4000  # no record: the bootloader will not start it
    assert not chip.gone


def test_a_transfer_error_mid_download_fails_without_writing_the_record(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path)
    chip = ModelChip(stall_on_block=12)
    with pytest.raises(RuntimeFailure, match="USB error") as err:
        install(image_path, make_backend(chip))
    assert err.value.exit_status == 1 and "\n" not in str(err.value)
    assert all(address != RECORD for _, address, _ in chip.writes())
    assert chip.read(RECORD, 0x4000) == b"\xff" * 0x4000
    assert len(chip.writes()) == 12  # it stopped at the failing block
    assert not chip.gone


def test_a_read_protected_chip_is_refused_in_one_line_and_left_alone(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path)
    chip = ModelChip(protected=True)
    before = bytes(chip.flash)
    with pytest.raises(RuntimeFailure) as err:
        install(image_path, make_backend(chip))
    message = str(err.value)
    assert err.value.exit_status == 1
    assert message.startswith("read protection is on; remove it with") and "mass-erases" in message
    assert "\n" not in message
    assert chip.flash == before and chip.protected
    dnloads = [r for r in chip.requests if r[0] == "DNLOAD"]
    assert dnloads == [("DNLOAD", 0, bytes([0x41]) + RECORD.to_bytes(4, "little"))]  # one erase, nothing else
    assert not any(r[0] == "UPLOAD" for r in chip.requests)


def test_no_device_names_what_was_searched_and_how_to_enter_dfu(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path)
    with pytest.raises(RuntimeFailure, match=r"no USB DFU device 0483:df11 found; .*BOOT0 high") as err:
        install(image_path, make_backend())
    assert err.value.exit_status == 1


def test_a_serial_that_matches_no_device_lists_the_connected_ones(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path)
    with pytest.raises(RuntimeFailure, match=r"with serial NOPE \(connected: AAA\)"):
        install(image_path, make_backend(ModelChip(serial="AAA")), serial="NOPE")


# ---- bad input and ambiguity: exit 2

def test_two_devices_are_refused_listing_their_serials_and_serial_picks_one(tmp_path, make_backend):
    image_path, image, payload, boot = make_files(tmp_path, payload_size=4000)
    first, second = ModelChip(serial="11111111", address=5), ModelChip(serial="22222222", address=6)
    backend = make_backend(first, second)
    with pytest.raises(UserError, match=r"2 USB DFU devices 0483:df11 .*serials 11111111, 22222222.*--serial") as err:
        install(image_path, backend)
    assert err.value.exit_status == 2
    assert first.log == second.log == []

    install(image_path, backend, serial="22222222")
    assert second.flash == expected_flash(boot, image[:36], payload)
    assert first.log == [] and first.flash == b"\xff" * FLASH_SIZE


def test_an_image_for_the_host_board_is_refused_before_anything_is_sent(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path, board=1, load_address=0)
    backend = make_backend(ModelChip())
    with pytest.raises(UserError, match="board 1, not for the STM32F405/407") as err:
        install(image_path, backend)
    assert err.value.exit_status == 2
    assert backend.calls == 0


def test_an_image_linked_for_another_address_is_refused(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path, load_address=0x08008000)
    backend = make_backend(ModelChip())
    with pytest.raises(UserError, match="linked for 0x08008000; the application slot starts at 0x0800c000"):
        install(image_path, backend)
    assert backend.calls == 0


def test_a_broken_image_is_refused(tmp_path, make_backend):
    image_path, image, *_ = make_files(tmp_path)
    image_path.write_bytes(image[:-1])
    backend = make_backend(ModelChip())
    with pytest.raises(UserError, match="truncated payload"):
        install(image_path, backend)
    with pytest.raises(UserError, match="not found"):
        install(tmp_path / "nothing.lpfw", backend)
    assert backend.calls == 0


def test_a_missing_bootloader_is_refused(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path)
    (tmp_path / "bootloader.bin").unlink()
    backend = make_backend(ModelChip())
    with pytest.raises(UserError, match=r"bootloader .*bootloader.bin not found .*--bootloader PATH") as err:
        install(image_path, backend)
    assert err.value.exit_status == 2
    with pytest.raises(UserError, match="bootloader .*elsewhere.bin not found"):
        install(image_path, backend, bootloader=tmp_path / "elsewhere.bin")
    assert backend.calls == 0


def test_an_oversized_or_implausible_bootloader_is_refused(tmp_path, make_backend):
    image_path, image, *_ = make_files(tmp_path)
    backend = make_backend(ModelChip())
    big = tmp_path / "big.bin"
    big.write_bytes(fake_bootloader(0x8001))
    with pytest.raises(UserError, match="is 32769 bytes; sectors 0-1 hold 32768"):
        install(image_path, backend, bootloader=big)
    application = tmp_path / "app.bin"  # linked for the slot: its reset vector is past sectors 0-1
    application.write_bytes(struct.pack("<II", 0x20020000, SLOT + 0x201) + bytes(1000))
    with pytest.raises(UserError, match="reset vector 0x0800c201 is not a Thumb address inside it"):
        install(image_path, backend, bootloader=application)
    with pytest.raises(UserError, match="is a .lpfw image; the bootloader is the raw bootloader.bin"):
        install(image_path, backend, bootloader=image_path)
    text = tmp_path / "notes.txt"
    text.write_bytes(b"hello, this is not firmware")
    with pytest.raises(UserError, match="initial stack pointer 0x6c6c6568 is not in RAM"):
        install(image_path, backend, bootloader=text)
    assert backend.calls == 0


def test_an_image_larger_than_the_chips_flash_is_refused_before_erasing(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path, payload_size=480 * 1024 + 1)
    chip = ModelChip(alt_strings=["@Internal Flash  /0x08000000/04*016Kg,01*064Kg,03*128Kg"])  # a 512 KB part
    with pytest.raises(UserError, match=r"the payload \(491521 bytes at 0x0800c000\) does not fit .*512 KB") as err:
        install(image_path, make_backend(chip))
    assert err.value.exit_status == 2
    assert chip.log == [] and not any(r[0] == "DNLOAD" for r in chip.requests)


def test_a_device_without_internal_flash_is_not_taken_for_the_rom_bootloader(tmp_path, make_backend):
    image_path, *_ = make_files(tmp_path)
    chip = ModelChip(alt_strings=["@SPI Flash /0x90000000/64*004Kg"])
    with pytest.raises(RuntimeFailure, match="no '@Internal Flash' alt setting .*SPI Flash"):
        install(image_path, make_backend(chip))
    assert chip.log == []


# ---- the layout string

def test_parse_memory_layout_of_the_stm32f4_rom():
    layout = dfuse.parse_memory_layout("@Internal Flash  /0x08000000/04*016Kg,01*064Kg,07*128Kg")
    assert layout.name == "Internal Flash"
    assert [s.size // 1024 for s in layout.sectors] == [16] * 4 + [64] + [128] * 7
    assert layout.sectors[5].address == 0x08020000 and layout.sectors[-1].end == 0x08100000
    assert all(s.readable and s.erasable and s.writable for s in layout.sectors)
    assert [s.address for s in layout.covering(0x08004000, 0x4001)] == [0x08004000, 0x08008000]
    with pytest.raises(ValueError, match="0x08100000 is not in"):
        layout.covering(0x080FFFFF, 2)


def test_parse_memory_layout_attributes_units_and_several_regions():
    option_bytes = dfuse.parse_memory_layout("@Option Bytes  /0x1FFFC000/01*016 e")
    (sector,) = option_bytes.sectors
    assert (sector.address, sector.size, sector.readable, sector.erasable, sector.writable) == (
        0x1FFFC000, 16, True, False, True)
    two = dfuse.parse_memory_layout("@X/0x0/02*001Ka,01*001Mg/0x20000000/01*512 d")
    assert [(s.address, s.size) for s in two.sectors] == [(0, 1024), (1024, 1024), (2048, 1 << 20),
                                                         (0x20000000, 512)]
    assert not two.sectors[0].writable and two.sectors[3].writable and not two.sectors[3].readable
    for bad in ("Internal Flash /0x08000000/04*016Kg", "@F/0x08000000", "@F/zz/01*016Kg", "@F/0x0/4x16Kg",
                "@F/0x0/00*016Kg"):
        with pytest.raises(ValueError):
            dfuse.parse_memory_layout(bad)


# ---- CLI glue

def test_add_dfu_arguments_defaults_and_hex_ids():
    parser = argparse.ArgumentParser()
    dfu.add_dfu_arguments(parser)
    args = parser.parse_args([])
    assert (args.dfu, args.vid, args.pid, args.serial, args.bootloader) == (False, 0x0483, 0xDF11, None, None)
    args = parser.parse_args(["--dfu", "--vid", "1209", "--pid", "0x4c50", "--serial", "S1", "--bootloader", "b"])
    assert (args.dfu, args.vid, args.pid, args.serial, args.bootloader) == (True, 0x1209, 0x4C50, "S1", "b")
    with pytest.raises(SystemExit):
        parser.parse_args(["--vid", "stm"])


def test_latpanel_flash_dfu_through_the_cli(tmp_path, make_backend, monkeypatch, capsys):
    from latpanel import cli

    image_path, image, payload, boot = make_files(tmp_path)
    chip = ModelChip()
    backend = make_backend(chip)
    monkeypatch.setattr(dfu, "default_backend", lambda: backend)
    assert cli.main(["flash", "--dfu", str(image_path)]) == 0
    assert chip.flash == expected_flash(boot, image[:36], payload)

    chip_a, chip_b = ModelChip(serial="A1"), ModelChip(serial="B2", address=7)
    backend = make_backend(chip_a, chip_b)
    monkeypatch.setattr(dfu, "default_backend", lambda: backend)
    capsys.readouterr()
    assert cli.main(["flash", "--dfu", str(image_path)]) == 2
    err = capsys.readouterr().err
    assert "A1, B2" in err and "--serial" in err and len(err.strip().splitlines()) == 1
