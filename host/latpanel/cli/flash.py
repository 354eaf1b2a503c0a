"""`latpanel flash`: install a `.lpfw` firmware image over the panel's own link (or, with --dfu,
through the STM32's ROM DfuSe bootloader onto a blank board)."""
from __future__ import annotations

import json
import sys

from .arg_types import positive
from ..errors import RuntimeFailure, UserError

DEFAULT_BAUD = 2_000_000  # the STM32F4 port's default (LP_STM32_BAUD); ignored by ptys and sim://
PROBE_TIMEOUT = 0.5


def _dfu_module():
    """latpanel.flash.dfu when it is installed (it brings --dfu), else None."""
    try:
        from ..flash import dfu
    except ImportError:
        return None
    return dfu if hasattr(dfu, "flash_dfu") and hasattr(dfu, "add_dfu_arguments") else None


def configure(fl) -> None:
    """The `latpanel flash` parser's options and handler."""
    fl.description = ("Install IMAGE on the panel on PORT: read its INFO, refuse an image for another board "
                      "(always) or another layout (unless --force), switch it into its bootloader, erase and "
                      "write only the sectors that differ, verify the whole image's CRC, boot it and read the "
                      "new firmware version back. The previous firmware keeps running unless the update "
                      "started; a cut-off update leaves the device in its bootloader, ready for another try. "
                      "Exit 2 for an image that is wrong (truncated, bad CRC, other board or layout), 1 for "
                      "device or link failures.")
    fl.add_argument("image", metavar="IMAGE", help="the .lpfw file (make firmware writes build/firmware/*/latpanel.lpfw)")
    fl.add_argument("--port", metavar="PORT",
                    help="serial port or pyserial URL (/dev/ttyUSB0, a `latpanel sim` pty, sim://LAYOUT.json?flash=F), "
                         "hid:VID:PID or usb:VID:PID (USB HID or bulk), "
                         "or auto (the one device of the image's board that answers)")
    fl.add_argument("--baud", type=positive(int), default=DEFAULT_BAUD, metavar="BAUD",
                    help=f"UART baud rate (default {DEFAULT_BAUD})")
    fl.add_argument("--timeout", type=positive(float), default=5.0, metavar="S",
                    help="seconds to wait for INFO after opening, entering the bootloader and booting (default 5)")
    fl.add_argument("--force", action="store_true", help="flash an image built for another layout")
    fl.add_argument("--no-boot", action="store_true",
                    help="stay in the bootloader after verifying (the new image starts at the next reset)")
    fl.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    dfu = _dfu_module()
    if dfu is not None:
        dfu.add_dfu_arguments(fl)
    fl.set_defaults(handler=_flash)


def load_image(path: str):
    """The checked image of a file; UserError (one line, naming the file) for anything wrong."""
    from ..flash.image import read_image

    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise UserError(f"cannot read {path}: {exc.strerror}") from None
    try:
        return read_image(data)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


def open_port(port: str, baud: int):
    """The port as a stream.transport.Transport (any form: serial, sim://, hid:, usb:)."""
    from .port import open_link

    return open_link(port, baud)


def find_port(board_id: int, baud: int, timeout: float = PROBE_TIMEOUT) -> str:
    """--port auto: the one port (serial, `latpanel sim` pty, HID) whose device, application or
    bootloader, is of this board, found by the probe every command's auto uses (stream.discovery);
    none is a RuntimeFailure (exit 1), several a UserError (exit 2), as for the other commands."""
    from ..protocol.constants import board_text
    from ..stream.discovery import discover

    seen = [p for p in discover(timeout, baud=baud) if p.get("board_id") is not None]
    match = [p["port"] for p in seen if p["board_id"] == board_id]
    if len(match) == 1:
        return match[0]
    if not match:
        listed = ", ".join(f"{p['port']} (board {p['board_id']})" for p in seen)
        others = f"; devices seen: {listed}" if seen else ""
        raise RuntimeFailure(f"--port auto: no device of board {board_text(board_id)} answered{others}")
    raise UserError(f"--port auto: {len(match)} devices of board {board_text(board_id)} answered "
                    f"({', '.join(match)}); choose one with --port")


def summary_text(s: dict) -> str:
    old, new = s.get("old_version") or "none", s.get("new_version", "?")
    board = s.get("board", "?")
    where = f" (board {board}, layout {s['layout_id']})" if "layout_id" in s else f" (board {board})"
    written, skipped = s.get("sectors_written", "?"), s.get("sectors_skipped", 0)
    total = s.get("sectors_total", "?")
    line = (f"flashed {s.get('image', '?')}: firmware {old} -> {new}{where}, {written} of {total} sectors written, "
            f"{skipped} skipped, {s.get('bytes_written', '?')} bytes in {s.get('seconds', 0.0):.2f} s")
    if s.get("booted") is False:
        line += "; left in the bootloader (--no-boot): the new image starts at the next reset"
    return line


def _interrupted(state: str) -> str:
    if state == "application":
        return "latpanel: interrupted before anything was written; the device runs its previous firmware"
    if state == "bootloader":
        return ("latpanel: interrupted; the device is left in its bootloader (safe: no image was half-written); "
                "run latpanel flash again, or reset it")
    if state == "updating":
        return ("latpanel: interrupted mid-update; the device is left in its bootloader (safe: it never starts a "
                "half-written image); run latpanel flash again to finish")
    return "latpanel: interrupted after the update completed"


def _device_clock(link) -> dict:
    """A simulated board (a sim:// port) runs on its own clock, which may run slower or faster than
    the wall's (the emulated STM32F4 at speed=0): the update's timeouts count the board's time, so a
    busy host does not make a healthy board miss a reply."""
    runner = getattr(getattr(link, "serial", link), "runner", None)  # SerialTransport over sim://
    return {"clock": lambda: runner.now_ns / 1e9} if runner is not None else {}


def _flash(args) -> int:
    from ..flash.update import Updater
    from ..progress import Progress

    image = load_image(args.image)  # a bad image is refused before any port is opened
    if getattr(args, "dfu", False):
        dfu = _dfu_module()
        with Progress("flashing (DFU)") as progress:
            summary = dfu.flash_dfu(args.image, getattr(args, "bootloader", None), getattr(args, "vid", None),
                                    getattr(args, "pid", None), getattr(args, "serial", None), progress)
        print(json.dumps(summary) if args.json else summary_text({"image": args.image, **summary}))
        return 0
    if not args.port:
        raise UserError("--port PORT is required" + (" (or --dfu)" if _dfu_module() else ""))
    port = find_port(image.board_id, args.baud) if args.port == "auto" else args.port
    link = open_port(port, args.baud)
    updater = None
    try:
        with Progress("flashing") as progress:
            # reopen: a USB panel leaves the bus at each reset (into the bootloader and out of it)
            updater = Updater(link, image, name=args.image, port_name=port, force=args.force, boot=not args.no_boot,
                              progress=progress, hello_timeout=args.timeout, **_device_clock(link),
                              reopen=lambda: open_port(port, args.baud))
            summary = updater.run()
    except KeyboardInterrupt:
        print(_interrupted(updater.state if updater else "application"), file=sys.stderr)
        return 130
    finally:
        try:
            link.close()
        except Exception:
            pass
        if updater is not None:
            updater.link.close()  # the port opened again after a reset, if it was
    print(json.dumps(summary) if args.json else summary_text(summary))
    return 0
