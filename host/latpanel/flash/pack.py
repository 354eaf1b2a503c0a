"""The build's packer: wraps a built payload in a `.lpfw` header (protocol/FIRMWARE_IMAGE.md).

    python -m latpanel.flash.pack --board host|stm32f4 --layout-id HEX \\
        (--version V | --version-from firmware/src/lp_core.h) [--load-address A] PAYLOAD -o OUT

The firmware version has one source of truth, LP_FIRMWARE_VERSION in firmware/src/lp_core.h, which
--version-from parses; the layout id is the one `latpanel layout check --json` reports. Prints one
line naming the image with its size and CRCs; errors are one line, exit 2.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import zlib
from pathlib import Path

from ..errors import UserError
from . import stm32f4_map
from .image import BOARD_IDS, BOARD_STM32F4, HEADER_SIZE, read_image, version_text, write_image

DEFAULT_LOAD_ADDRESS = {BOARD_STM32F4: stm32f4_map.SLOT_ADDRESS}  # the slot after the bootloader and the record sector

_DEFINE = re.compile(r"^[ \t]*#[ \t]*define[ \t]+LP_FIRMWARE_VERSION[ \t]+(.+?)[ \t]*(?:/[*/].*)?$", re.M)
_INT = r"(0[xX][0-9a-fA-F]+|\d+)[uUlL]*"
_SHIFTED = re.compile(rf"^\(\s*\(\s*{_INT}\s*<<\s*16\s*\)\s*\|\s*\(\s*{_INT}\s*<<\s*8\s*\)\s*\|\s*{_INT}\s*\)$")
_PLAIN = re.compile(rf"^\(?\s*{_INT}\s*\)?$")


def parse_version(text: str) -> int:
    """A firmware version: MAJOR.MINOR.PATCH or an integer (decimal or 0x hex) as INFO carries it."""
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)", text.strip())
    if m:
        major, minor, patch = (int(g) for g in m.groups())
        if major > 0xFFFF or minor > 0xFF or patch > 0xFF:
            raise UserError(f"firmware version {text!r}: major <= 65535, minor and patch <= 255")
        return (major << 16) | (minor << 8) | patch
    try:
        value = int(text, 0)
    except ValueError:
        raise UserError(f"firmware version {text!r} is neither MAJOR.MINOR.PATCH nor an integer") from None
    if not 0 <= value <= 0xFFFFFFFF:
        raise UserError(f"firmware version {text!r} is not a u32")
    return value


def version_from_header(path: str | os.PathLike) -> int:
    """LP_FIRMWARE_VERSION from a C header: ((MAJ << 16) | (MIN << 8) | PATCH) or a plain literal."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise UserError(f"cannot read {path}: {exc.strerror}") from None
    found = _DEFINE.findall(text)
    if len(found) != 1:
        raise UserError(f"{path}: expected one '#define LP_FIRMWARE_VERSION', found {len(found)}")
    expr = found[0]
    m = _SHIFTED.match(expr)
    if m:
        major, minor, patch = (int(g, 0) for g in m.groups())
        if major > 0xFFFF or minor > 0xFF or patch > 0xFF:
            raise UserError(f"{path}: LP_FIRMWARE_VERSION {expr}: major <= 65535, minor and patch <= 255")
        return (major << 16) | (minor << 8) | patch
    m = _PLAIN.match(expr)
    if m:
        return parse_version(m.group(1))
    raise UserError(f"{path}: cannot read LP_FIRMWARE_VERSION {expr!r} (expected ((MAJ << 16) | (MIN << 8) | PATCH))")


def parse_board(text: str) -> int:
    if text in BOARD_IDS:
        return BOARD_IDS[text]
    try:
        value = int(text, 0)
    except ValueError:
        value = None
    if value not in BOARD_IDS.values():
        raise UserError(f"unknown board {text!r} (one of: {', '.join(f'{k} ({v})' for k, v in BOARD_IDS.items())})")
    return value


def parse_u32(what: str, text: str, base: int) -> int:
    try:
        value = int(text, base)
    except ValueError:
        raise UserError(f"{what} {text!r} is not {'a hex' if base == 16 else 'an'} integer") from None
    if not 0 <= value <= 0xFFFFFFFF:
        raise UserError(f"{what} {text!r} is not a u32")
    return value


def pack(payload_path: str | os.PathLike, out_path: str | os.PathLike, board_id: int, layout_id: int,
         firmware_version: int, load_address: int | None = None) -> bytes:
    """Writes the image for the payload file to out_path (atomically) and returns its bytes."""
    if load_address is None:
        load_address = DEFAULT_LOAD_ADDRESS.get(board_id, 0)
    try:
        payload = Path(payload_path).read_bytes()
    except OSError as exc:
        raise UserError(f"cannot read payload {payload_path}: {exc.strerror}") from None
    if not payload:
        raise UserError(f"payload {payload_path} is empty")
    image = write_image(payload, board_id, layout_id, firmware_version, load_address)
    read_image(image)  # the writer and the reader agree, or the build stops here
    out = Path(out_path)
    tmp = out.with_name(out.name + ".tmp")
    try:
        tmp.write_bytes(image)
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"cannot write {out_path}: {exc.strerror}") from None
    return image


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        raise UserError(f"{self.prog}: {message}")


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(prog="python -m latpanel.flash.pack", description="Wrap a firmware payload in a .lpfw image.")
    parser.add_argument("payload", metavar="PAYLOAD", help="latpanel.bin (stm32f4) or the host executable")
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help="the .lpfw to write")
    parser.add_argument("--board", required=True, help="host, stm32f4 or the board id (1, 2)")
    parser.add_argument("--layout-id", required=True, metavar="HEX", help="as `latpanel layout check --json`")
    ver = parser.add_mutually_exclusive_group(required=True)
    ver.add_argument("--version", metavar="V", help="MAJOR.MINOR.PATCH or the INFO integer")
    ver.add_argument("--version-from", metavar="HEADER", help="parse LP_FIRMWARE_VERSION from this C header")
    parser.add_argument("--load-address", metavar="A",
                        help=f"payload address (0x... ok); default 0x{stm32f4_map.SLOT_ADDRESS:08x} for stm32f4, 0 for host")
    try:
        args = parser.parse_args(argv)
        board = parse_board(args.board)
        layout_id = parse_u32("layout id", args.layout_id, 16)
        version = version_from_header(args.version_from) if args.version_from else parse_version(args.version)
        load = None if args.load_address is None else parse_u32("load address", args.load_address, 0)
        image = pack(args.payload, args.output, board, layout_id, version, load)
    except UserError as exc:
        print(f"latpanel.flash.pack: error: {exc}", file=sys.stderr)
        return exc.exit_status
    info = read_image(image)
    print(f"image: {args.output} ({len(image)} B, payload {info.payload_size} B CRC-32 0x{zlib.crc32(info.payload):08x}, "
          f"header {HEADER_SIZE} B; board {info.board_id}, layout {info.layout_id:08x}, "
          f"version {version_text(version)}, load 0x{info.load_address:08x})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
