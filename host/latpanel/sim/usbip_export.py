"""`latpanel sim --usbip`: the simulated board's USB device on a USB/IP server in the sim process.

The device is the panel's own (SimUsbDevice: the firmware's USB core in the simulator library; on
the emulated STM32F4, EmulatedPanel.usb_device(): the firmware's driver on the OTG_FS model), so
the board's link is USB: the pty and the link model are not used. The server (latpanel.usbip)
exports it as bus id 1-1 with full-speed timing (usbip/pacing.py), which is what a Linux kernel's
`usbip attach` or the host's own usbip:// transport imports.
"""
from __future__ import annotations

import contextlib

from ..errors import RuntimeFailure, UserError

DEFAULT_ADDRESS = "127.0.0.1:3240"  # usbipd's port (usbip_protocol.rst)
BUSID = "1-1"
# The runner's worker holds the panel for at most this much virtual time per step, so that each
# USB transaction gets the panel within about a bus frame even when the board runs slower than
# real time (the emulated STM32F4) and the worker would otherwise catch up in 50 ms steps.
USB_STEP_NS = 1_000_000


def parse_address(address: str) -> tuple[str, int]:
    """HOST[:PORT] (port 3240 when left out; 0 is a free port) -> (host, port); UserError otherwise."""
    from ..address import host_port
    from ..usbip import wire

    try:
        return host_port(address, wire.USBIP_PORT)
    except ValueError:
        raise UserError(f"--usbip {address}: not HOST or HOST:PORT") from None


class _Held:
    """A backend whose every call is made under `hold` (the runner's panel lock)."""

    def __init__(self, backend, hold) -> None:
        self._backend, self._hold = backend, hold

    def __getattr__(self, name):
        method = getattr(self._backend, name)

        def call(*args):
            with self._hold():
                return method(*args)

        return call


def device_for(runner):
    """The runner's panel as a USB device, every call under the runner's lock."""
    panel = runner.panel
    feed = runner.sent.feed if runner.sent is not None else None
    if hasattr(panel, "usb_device"):  # the emulated STM32F4: its firmware's OTG_FS driver
        with runner.reading():
            backend = panel.usb_device()
        if feed is not None and hasattr(backend, "on_stream"):
            backend.on_stream = feed
        return _Held(backend, runner.reading)
    from .usb import SimUsbDevice

    return SimUsbDevice(panel, hold=runner.reading, on_stream=feed)


def _report(busid: str, peer: str, attached: bool) -> None:
    import sys

    what = "imported by" if attached else "released by"
    print(f"latpanel sim: USB device {busid} {what} {peer}", file=sys.stderr, flush=True)


def start(runner, address: str, report: bool = False):
    """(the running server, the device's usbip:// URL). RuntimeFailure when it cannot listen. With
    report, each import and its end is a line on stderr (what `latpanel sim` shows)."""
    from ..usbip.server import UsbipServer

    host, port = parse_address(address)
    runner.max_step_ns = min(runner.max_step_ns, USB_STEP_NS)
    try:
        device = device_for(runner)
    except Exception as exc:  # the firmware's USB core did not enumerate: a broken build
        raise RuntimeFailure(f"--usbip: the simulated board's USB device does not enumerate: {exc}") from None
    server = UsbipServer({BUSID: device}, host=host, port=port)
    if report:
        server.on_session = _report
    try:
        server.start()
    except OSError as exc:
        with contextlib.suppress(Exception):
            server.close()
        raise RuntimeFailure(f"--usbip {address}: cannot listen: {exc.strerror or exc}") from None
    bound_host, bound_port = server.address
    return server, f"usbip://{bound_host}:{bound_port}/{BUSID}"
