"""What the USB/IP server exports: a USB device behind this synchronous interface. The firmware's
C USB device core implements it through ctypes for the simulator (issue 15), tests with a Python
fake; the server calls it from one thread at a time (its device lock), never concurrently.

Endpoints are named by address as in their descriptors: 0x01…0x0F OUT, 0x81…0x8F IN. The calls are
packet-level, as a host controller sees a device: transfer_out hands over one packet of at most
wMaxPacketSize bytes (b"" is a zero-length packet), transfer_in asks for one packet of at most
max_len bytes (min(wMaxPacketSize, room left in the URB)); a packet shorter than wMaxPacketSize
ends the transfer.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

# Linux's enum usb_device_speed, which is what USB/IP's speed field carries
SPEED_UNKNOWN, SPEED_LOW, SPEED_FULL, SPEED_HIGH, SPEED_WIRELESS, SPEED_SUPER = 0, 1, 2, 3, 4, 5


class EndpointHalted(Exception):
    """Raised by transfer_out / transfer_in for an endpoint that answers STALL (halted until the host
    clears it with CLEAR_FEATURE(ENDPOINT_HALT), which arrives through control()). The server
    completes the URB with -EPIPE. The method signatures stay as they are; a ctypes wrapper maps
    the core's "stalled" return code to this."""


class DeviceGone(Exception):
    """Raised by any call when the device has left the bus since the import's bus_reset(): a board
    that resets drops off USB and comes back as a new device, which the host enumerates again. The
    server ends the session (the connection closes, as usbipd's does when the exported device is
    unplugged, and the importer sees a disconnect); the device can then be imported again."""


@runtime_checkable
class UsbDeviceBackend(Protocol):
    def device_descriptor(self) -> bytes:
        """The 18-byte device descriptor."""

    def configuration_descriptor(self) -> bytes:
        """The whole configuration: wTotalLength bytes, interfaces, class descriptors, endpoints."""

    def speed(self) -> int:
        """USB/IP speed code (SPEED_FULL = 2)."""

    def control(self, setup: bytes, data_out: bytes) -> bytes | None:
        """A whole control transfer on EP0: the 8 setup bytes and the OUT data stage (b"" for an IN
        request or none); the IN data (may be b"", at most wLength), b"" for an OUT request that
        succeeded, None for STALL."""

    def transfer_out(self, ep: int, data: bytes) -> bool:
        """One OUT packet to endpoint address ep; False = NAK (no room; the host retries later)."""

    def transfer_in(self, ep: int, max_len: int) -> bytes | None:
        """One IN packet from endpoint address ep (0x8n), at most max_len bytes; None = NAK (nothing
        yet), b"" a zero-length packet."""

    def bus_reset(self) -> None:
        """A USB bus reset: the device goes to the default state (address 0, unconfigured)."""
