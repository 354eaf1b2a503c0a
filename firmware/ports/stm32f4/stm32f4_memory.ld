/* What the bootloader (boot.ld) and the application (stm32f4.ld) of the STM32F405/407 agree on:
 * the memory map and the fixed addresses through which they hand over. Both scripts INCLUDE this
 * file, so the two programs cannot disagree about them. It is the one statement of the map: flash.c
 * takes the record sector and the slot from the symbols below, firmware.mk the load address and
 * latpanel-full.bin's padding from the regions, and the host tools' constants
 * (host/latpanel/flash/stm32f4_map.py) are tested against this file (tests/test_stm32f4_map.py).
 *
 * Flash (RM0090 sectors; 1 MB, 512 KB parts end after sector 7):
 *   0x08000000  sectors 0-1  32 KB  BOOT: the bootloader, its vector table first, its signature
 *                                   at lp_stm32_boot_signature_at. Never written over the link.
 *                                   Two sectors: with its USB device (CDC) it is about 21 KB.
 *   0x08008000  sector 2     16 KB  RECORD: the installed image's 36-byte .lpfw header
 *                                   (protocol/SPEC.md section 8). Written by the bootloader.
 *   0x0800C000  sectors 3-11 976 KB the application slot: the application, its vector table
 *                                   first. The flash goal (<= 48 KB) is the length of APP, so a
 *                                   bigger application fails to link.
 * RAM (SRAM1 + SRAM2; the 64 KB CCM is not used):
 *   0x20000000  16 B   NOINIT: the boot request words (system.c), cleared by neither start-up
 *   0x20000010         .data, .bss, the stack at the top
 */
MEMORY
{
    BOOT   (rx)  : ORIGIN = 0x08000000, LENGTH = 32K
    RECORD (r)   : ORIGIN = 0x08008000, LENGTH = 16K
    APP    (rx)  : ORIGIN = 0x0800C000, LENGTH = 48K
    NOINIT (rw)  : ORIGIN = 0x20000000, LENGTH = 16
    RAM    (rwx) : ORIGIN = 0x20000010, LENGTH = 128K - 16
}

/* The map must be whole 16 KB sectors (RM0090 table 5: sectors 0-3 are 16 KB), in this order, with
 * nothing between: the bootloader, the record sector, the slot. */
ASSERT(ORIGIN(BOOT) == 0x08000000, "the bootloader must hold the reset vector's sector 0")
ASSERT(LENGTH(BOOT) % 16K == 0 && ORIGIN(BOOT) + LENGTH(BOOT) <= 0x08010000, "BOOT: whole 16 KB sectors of 0-3")
ASSERT(ORIGIN(RECORD) == ORIGIN(BOOT) + LENGTH(BOOT) && LENGTH(RECORD) == 16K, "RECORD: the 16 KB sector after BOOT")
ASSERT(ORIGIN(APP) == ORIGIN(RECORD) + LENGTH(RECORD), "the slot starts right after the record sector")
/* The record sector: region offset 0 of lp_port_flash_* (flash.c). */
lp_stm32_record_sector = ORIGIN(RECORD);

/* Right after the bootloader's vector table (98 words = 0x188 bytes). */
LP_STM32_BOOT_SIGNATURE_OFFSET = 0x200;
lp_stm32_boot_signature_at = ORIGIN(BOOT) + LP_STM32_BOOT_SIGNATURE_OFFSET;
/* The application's vector table: the slot's first byte, the image's load_address. */
lp_stm32_app_vectors = ORIGIN(APP);

/* Space kept free for the main stack (and interrupt frames) at the top of RAM: the link fails
 * when .data + .bss leave less than this. */
STACK_SIZE = 4K;
