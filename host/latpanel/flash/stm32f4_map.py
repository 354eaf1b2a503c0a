"""The STM32F405/407's flash map as the host tools need it: firmware/ports/stm32f4/stm32f4_memory.ld
states it (the bootloader and the application link against that file); these constants are checked
against it by tests/test_stm32f4_map.py, so the two cannot drift apart.

    sectors 0-1  0x08000000  32 KB   the bootloader (with its USB device)
    sector 2     0x08008000  16 KB   the record sector (the installed image's .lpfw header)
    sectors 3-11 0x0800C000  976 KB  the application slot: an image's load_address
"""
from __future__ import annotations

BOOT_ADDRESS = 0x08000000
BOOT_SIZE = 0x8000            # sectors 0-1
RECORD_ADDRESS = BOOT_ADDRESS + BOOT_SIZE   # sector 2
RECORD_SIZE = 0x4000
SLOT_ADDRESS = RECORD_ADDRESS + RECORD_SIZE  # sector 3: the application slot, an image's load_address
