"""The `.lpfw` firmware image (protocol/FIRMWARE_IMAGE.md): round trip, every refusal as one line,
and the images `make firmware` writes for the host and the STM32F4 boards."""
import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from latpanel.errors import UserError
from latpanel.flash import HEADER_SIZE, FirmwareImage, read_image, write_image
from latpanel.flash.pack import main as pack_main
from latpanel.flash.pack import version_from_header

ROOT = Path(__file__).resolve().parents[1]
PAYLOAD = bytes(range(256)) * 5 + b"tail"
ARGS = dict(board_id=2, layout_id=0x17B93211, firmware_version=0x000102, load_address=0x0800C000)


def image() -> bytes:
    return write_image(PAYLOAD, **ARGS)


def refusal(data: bytes) -> str:
    with pytest.raises(UserError) as exc:
        read_image(data)
    msg = str(exc.value)
    assert msg and "\n" not in msg
    return msg


def test_round_trip_and_exact_header_bytes():
    data = image()
    assert len(data) == HEADER_SIZE + len(PAYLOAD) and HEADER_SIZE == 36
    head = struct.pack("<4sHHHHIIIII", b"LPFW", 1, 36, 2, 0, 0x17B93211, 0x102, len(PAYLOAD), zlib.crc32(PAYLOAD),
                       0x0800C000)
    assert data == head + struct.pack("<I", zlib.crc32(head)) + PAYLOAD
    img = read_image(data)
    assert isinstance(img, FirmwareImage)
    assert (img.format_version, img.header_size, img.board_id, img.flags, img.layout_id, img.firmware_version,
            img.payload_size, img.payload_crc, img.load_address) == (1, 36, 2, 0, 0x17B93211, 0x102, len(PAYLOAD),
                                                                     zlib.crc32(PAYLOAD), 0x0800C000)
    assert img.payload == PAYLOAD and img.header_crc == zlib.crc32(data[:32])
    assert read_image(write_image(b"x", 1, 0, 0, 0)).payload == b"x"


def test_writer_refuses_values_out_of_range():
    for kw in (dict(board_id=1 << 16), dict(layout_id=-1), dict(firmware_version=1 << 32), dict(load_address=-4)):
        with pytest.raises(UserError):
            write_image(PAYLOAD, **{**ARGS, **kw})


@pytest.mark.parametrize("cut", range(HEADER_SIZE))
def test_truncated_at_every_header_offset(cut):
    msg = refusal(image()[:cut])
    assert f"too short: {cut} bytes, the header is 36" in msg


@pytest.mark.parametrize("bit", range(HEADER_SIZE * 8))
def test_flipped_bit_in_header(bit):
    data = bytearray(image())
    data[bit // 8] ^= 1 << (bit % 8)
    msg = refusal(bytes(data))
    offset = bit // 8
    if offset < 4:
        assert "bad magic" in msg
    elif offset < 6:
        assert "unknown format version" in msg
    elif offset < 8:
        assert "header size" in msg
    else:
        assert "header CRC mismatch" in msg


@pytest.mark.parametrize("bit", [0, 7, 8 * 100 + 3, 8 * len(PAYLOAD) - 1])
def test_flipped_bit_in_payload(bit):
    data = bytearray(image())
    data[HEADER_SIZE + bit // 8] ^= 1 << (bit % 8)
    assert "payload CRC mismatch" in refusal(bytes(data))


def test_wrong_magic():
    assert "bad magic" in refusal(b"\x7fELF" + image()[4:])
    assert "bad magic" in refusal(b"LPFX")
    assert "bad magic" in refusal(b"X")


def test_unknown_format_version_and_header_size_even_with_a_good_crc():
    def patched(offset, value):
        head = bytearray(image()[:32])
        struct.pack_into("<H", head, offset, value)
        return bytes(head) + struct.pack("<I", zlib.crc32(head)) + PAYLOAD
    assert "unknown format version 2 (this reader knows 1)" in refusal(patched(4, 2))
    assert "header size 40, format version 1 has 36" in refusal(patched(6, 40))
    assert "reserved flags 0x0001 are not zero" in refusal(patched(10, 1))


def test_truncated_payload_names_both_sizes():
    data = image()
    for cut in (HEADER_SIZE, HEADER_SIZE + 1, len(data) - 1):
        msg = refusal(data[:cut])
        assert f"truncated payload (header says {len(PAYLOAD)} bytes, file has {cut - HEADER_SIZE})" in msg


def test_trailing_bytes():
    assert f"3 trailing bytes after the {len(PAYLOAD)}-byte payload" in refusal(image() + b"\0\0\0")
    assert "1 trailing bytes" in refusal(image() + b"L")


def test_pack_cli(tmp_path, capsys):
    (tmp_path / "p.bin").write_bytes(PAYLOAD)
    (tmp_path / "v.h").write_text("#define LP_FIRMWARE_VERSION ((2u << 16) | (3u << 8) | 4u) /* x */\n")
    out = tmp_path / "o.lpfw"
    assert pack_main(["--board", "stm32f4", "--layout-id", "17b93211", "--version-from", str(tmp_path / "v.h"),
                      str(tmp_path / "p.bin"), "-o", str(out)]) == 0
    line = capsys.readouterr().out
    assert line.count("\n") == 1 and str(out) in line and f"0x{zlib.crc32(PAYLOAD):08x}" in line
    img = read_image(out.read_bytes())
    assert (img.board_id, img.layout_id, img.firmware_version, img.load_address) == (2, 0x17B93211, 0x020304,
                                                                                     0x0800C000)
    assert pack_main(["--board", "host", "--layout-id", "1", "--version", "1.2.3", "--load-address", "0",
                      str(tmp_path / "p.bin"), "-o", str(out)]) == 0
    img = read_image(out.read_bytes())
    assert (img.board_id, img.firmware_version, img.load_address) == (1, 0x010203, 0)
    capsys.readouterr()
    assert pack_main(["--board", "esp32", "--layout-id", "1", "--version", "1", str(tmp_path / "p.bin"), "-o",
                      str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown board 'esp32'" in err


def core_version() -> int:
    return version_from_header(ROOT / "firmware" / "src" / "lp_core.h")


def test_core_version_is_parsed_from_lp_core_h():
    assert core_version() == 0x000100  # ((0u << 16) | (1u << 8) | 0u) today; update with the header


def build(board: str) -> tuple[Path, str]:
    from firmware_build import make_firmware

    return make_firmware(board, "hw_layouts/hex256.json")


def layout_id() -> int:
    r = subprocess.run([sys.executable, "-m", "latpanel", "layout", "check", str(ROOT / "hw_layouts" / "hex256.json"),
                        "--json"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return int(json.loads(r.stdout)["layout_id"], 16)


def check_built(out: Path, stdout: str, board_id: int, payload: Path, load_address: int) -> None:
    lpfw = out / "latpanel.lpfw"
    data = lpfw.read_bytes()
    img = read_image(data)
    assert (img.board_id, img.layout_id, img.firmware_version, img.load_address) == (board_id, layout_id(),
                                                                                     core_version(), load_address)
    assert img.payload == payload.read_bytes()
    lines = [ln for ln in stdout.splitlines() if str(lpfw) in ln and f"{len(data)} B" in ln]
    assert len(lines) == 1 and f"0x{img.payload_crc:08x}" in lines[0], stdout


def test_make_firmware_host_writes_lpfw():
    out, stdout = build("host")
    check_built(out, stdout, 1, out / "latpanel", 0)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_make_firmware_stm32f4_writes_lpfw():
    out, stdout = build("stm32f4")
    check_built(out, stdout, 2, out / "latpanel.bin", 0x0800C000)
