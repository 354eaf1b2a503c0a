"""pyserial URL handler `sim://LAYOUT.json?baud=…&ber=…&drop=…&latency=…&seed=…&speed=…&board=…&flash=…`.

`serial.serial_for_url("sim://hw_layouts/hex256.json")` starts an in-process simulated panel for
that layout and returns a port object talking to it, like pyserial's `loop://`. Relative paths
resolve against the current directory (`sim:///abs/path.json` for an absolute one). pyserial finds
this module once "latpanel.sim" is in `serial.protocol_handler_packages` (latpanel.sim.serial_url).

Parameters (all optional):
    baud     pace the link as an 8N1 UART at this rate (default: unpaced)
    latency  one-way link latency in seconds (default 0)
    ber      bit-error rate per data bit, 0..1 (default 0)
    drop     byte-drop probability, 0..1 (default 0)
    seed     seed of the fault injection RNG (default 0)
    speed    virtual time per wall time, 0 = as fast as possible (default 1)
    board    the board's layout file when it differs from the firmware's (default: the same)
    flash    the host port's flash file: a board with a bootloader whose logic runs on the file
             (created erased when missing; default: no bootloader, the flash in memory)
    chip     stm32f4: the emulated STM32F405 running the real binaries (latpanel.emu) instead of
             the firmware core on the host port; needs image (or an existing flash file: the chip's
             whole 1 MB flash)
    image    with chip=stm32f4: the flash image for 0x08000000 (latpanel-full.bin)

A bad URL, parameter or layout raises ValueError (what pyserial's callers expect for a malformed
URL); `port.runner` is the SimRunner, `port.runner.panel` the SimPanel.
"""
from __future__ import annotations

import os
import time
import urllib.parse

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from .link import NS, LinkConfig

PARAMS = ("baud", "latency", "ber", "drop", "seed", "speed", "board", "flash", "chip", "image")


def parse_url(url: str) -> tuple[str, dict]:
    """(layout path, settings) of a sim:// URL; ValueError when anything is wrong."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "sim":
        raise ValueError(f"expected a URL of the form sim://LAYOUT.json[?baud=B&ber=P&drop=P&latency=S&seed=N], "
                         f"not {url!r}")
    path = urllib.parse.unquote(parts.netloc + parts.path)
    if not path:
        raise ValueError(f"{url}: no layout file (sim://PATH/TO/LAYOUT.json)")
    from ..layout.shipped import resolve

    path = resolve(path)  # sim://quad1024: the shipped layout
    settings: dict = {}
    for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True, strict_parsing=False).items():
        if key not in PARAMS:
            raise ValueError(f"{url}: unknown parameter {key!r} (known: {', '.join(PARAMS)})")
        value = values[-1]
        try:
            if key in ("baud", "seed"):
                v = int(value)
                if v < 0:
                    raise ValueError
            elif key == "chip":
                v = value
                if v != "stm32f4":
                    raise ValueError
            elif key in ("board", "flash", "image"):
                v = value
                if not v:
                    raise ValueError
                if key == "board":
                    v = resolve(v)
            else:
                v = float(value)
                if not v >= 0 or v == float("inf") or (key in ("ber", "drop") and v > 1):
                    raise ValueError
        except ValueError:
            what = "a probability in [0, 1]" if key in ("ber", "drop") else \
                "a file" if key in ("board", "flash", "image") else \
                "stm32f4 (the one emulated chip)" if key == "chip" else "a non-negative number"
            raise ValueError(f"{url}: {key}={value!r} is not {what}") from None
        settings[key] = v
    return path, settings


def link_config(settings: dict) -> LinkConfig:
    return LinkConfig(baud=settings.get("baud") or None, latency_ns=int(round(settings.get("latency", 0.0) * NS)),
                      ber=settings.get("ber", 0.0), drop=settings.get("drop", 0.0), seed=settings.get("seed", 0))


def check_layout(path: str, what: str = "layout") -> None:
    """ValueError (one line) unless path is a valid layout file."""
    from ..errors import UserError
    from ..layout.load import load_layout

    if not os.path.exists(path):
        raise ValueError(f"{what} {path}: no such file")
    try:
        load_layout(path)
    except UserError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"invalid {what} {path}: {first}") from None


class Serial(SerialBase):
    """A serial port whose other end is a simulated panel."""

    BAUDRATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000, 2000000, 3000000,
                 4000000)

    def __init__(self, *args, **kwargs) -> None:
        self.runner = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self._port is None:
            raise SerialException("port must be configured before it can be used")
        if self.is_open:
            raise SerialException("port already open")
        path, settings = parse_url(self._port)
        check_layout(path)
        if "board" in settings:
            check_layout(settings["board"], "board layout")
        from ..errors import RuntimeFailure, UserError
        from .engine import check_flash_file
        from .runner import SimRunner

        try:
            panel = None
            if settings.get("chip") == "stm32f4":
                from ..emu.panel import EmulatedPanel

                panel = EmulatedPanel(path, settings.get("image"), flash_file=settings.get("flash"))
            elif "image" in settings:
                raise UserError("image= is for chip=stm32f4")
            elif "flash" in settings:
                check_flash_file(settings["flash"])
            self.runner = SimRunner(path, link_config(settings), board_layout_path=settings.get("board"),
                                    speed=settings.get("speed", 1.0), tap_sent=True, flash_file=settings.get("flash"),
                                    panel=panel)
        except UserError as exc:  # a flash file that cannot be one: a bad parameter
            raise ValueError(str(exc)) from None
        except (OSError, RuntimeError, RuntimeFailure) as exc:  # e.g. the engine library did not build
            raise SerialException(f"cannot start the simulator for {path}: {exc}") from None
        self.runner.start()
        self.is_open = True

    def close(self) -> None:
        if self.runner is not None:
            runner, self.runner = self.runner, None
            runner.close()
        self.is_open = False

    def from_url(self, url: str) -> str:  # pyserial's handlers have it; parse_url does the work
        return parse_url(url)[0]

    def _reconfigure_port(self) -> None:
        pass

    def _check_open(self):
        if not self.is_open or self.runner is None:
            raise PortNotOpenError()
        if not self.runner.running:
            raise SerialException("the simulated panel stopped")
        return self.runner

    @property
    def in_waiting(self) -> int:
        return self._check_open().in_waiting

    def read(self, size: int = 1) -> bytes:
        runner = self._check_open()
        if size <= 0:
            return b""
        timeout = self._timeout
        deadline = None if timeout is None else time.monotonic() + timeout
        out = bytearray()
        while len(out) < size:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            out += runner.read(size - len(out), left)
            if deadline is not None and time.monotonic() >= deadline:
                break
            if not runner.running:
                break
        return bytes(out)

    def write(self, data) -> int:
        return self._check_open().write(serial.to_bytes(data))

    def flush(self) -> None:
        self._check_open()

    def reset_input_buffer(self) -> None:
        self._check_open().reset_input_buffer()

    def reset_output_buffer(self) -> None:
        self._check_open()

    def cancel_read(self) -> None:
        pass

    def cancel_write(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
