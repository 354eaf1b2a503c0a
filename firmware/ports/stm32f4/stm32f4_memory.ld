/* What the bootloader (boot.ld) and the application (stm32f4.ld) of the STM32F405/407 agree on:
 * the memory map and the fixed addresses through which they hand over. Both scripts INCLUDE this
 * file, so the two programs cannot disagree about them.
 *
 * Flash (RM0090 sectors; 1 MB, 512 KB parts end after sector 7):
 *   0x08000000  sector 0      16 KB  BOOT: the bootloader, its vector table first, its signature
 *                                    at lp_stm32_boot_signature_at. Never written over the link.
 *   0x08004000  sector 1      16 KB  the record sector: the installed image's 36-byte .lpfw
 *                                    header (protocol/SPEC.md section 8). Written by the bootloader.
 *   0x08008000  sectors 2-11 992 KB  the application slot: the application, its vector table
 *                                    first. The flash goal (<= 48 KB) is the length of APP, so a
 *                                    bigger application fails to link.
 * RAM (SRAM1 + SRAM2; the 64 KB CCM is not used):
 *   0x20000000  16 B   NOINIT: the boot request words (system.c), cleared by neither start-up
 *   0x20000010         .data, .bss, the stack at the top
 */
MEMORY
{
    BOOT   (rx)  : ORIGIN = 0x08000000, LENGTH = 16K
    APP    (rx)  : ORIGIN = 0x08008000, LENGTH = 48K
    NOINIT (rw)  : ORIGIN = 0x20000000, LENGTH = 16
    RAM    (rwx) : ORIGIN = 0x20000010, LENGTH = 128K - 16
}

/* Right after the bootloader's vector table (98 words = 0x188 bytes). */
LP_STM32_BOOT_SIGNATURE_OFFSET = 0x200;
lp_stm32_boot_signature_at = ORIGIN(BOOT) + LP_STM32_BOOT_SIGNATURE_OFFSET;
/* The application's vector table: the slot's first byte, the image's load_address. */
lp_stm32_app_vectors = ORIGIN(APP);

/* Space kept free for the main stack (and interrupt frames) at the top of RAM: the link fails
 * when .data + .bss leave less than this. */
STACK_SIZE = 4K;
