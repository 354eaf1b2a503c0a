"""The device electronic signature in system memory (RM0090 Rev 21 39.1-39.2), read-only:

    0x1FFF7A10  U_ID[95:0] (39.1): bits 31:0 X and Y wafer coordinates, 39:32 the wafer number,
                95:40 the lot number (ASCII)
    0x1FFF7A22  F_SIZE (39.2), 16 bits: the flash size in Kbytes (0x0400 = 1024 Kbytes)

`device_signature()` gives the bytes from 0x1FFF7A10 to 0x1FFF7A23 (F_SIZE ends the last word);
the bytes between the UID and F_SIZE, which RM0090 does not describe, read 0xFF."""
from __future__ import annotations

import struct

DEVICE_SIGNATURE_ADDRESS = 0x1FFF_7A10
FLASH_SIZE_ADDRESS = 0x1FFF_7A22
# an invented but well-formed ID: X = 0x002B, Y = 0x0037, wafer 7, lot "LPANEL0"
DEFAULT_UID = struct.pack("<HHB", 0x0037, 0x002B, 7) + b"LPANEL0"


def device_signature(uid: bytes = DEFAULT_UID, flash_kb: int = 1024) -> bytes:
    if len(uid) != 12:
        raise ValueError("the unique ID is 96 bits (12 bytes)")
    gap = FLASH_SIZE_ADDRESS - DEVICE_SIGNATURE_ADDRESS - len(uid)
    return uid + b"\xff" * gap + struct.pack("<H", flash_kb)
