/* STM32F405/407 (1 MB flash, 128 KB SRAM1+SRAM2 at 0x20000000; the 64 KB CCM is not used).
 *
 * Flash map (RM0090 sectors):
 *   0x08000000  sector 0      16 KB  BOOT: reserved for the bootloader (issue 7). Until there is
 *                                    one, it holds only the 0x40-byte reset stub of startup.c
 *                                    (.boot_stub), which points VTOR at the application and jumps
 *                                    to it. This is what lets QEMU's -kernel (which always takes
 *                                    SP/PC from 0x08000000, VTOR 0 aliased to flash) and a bare
 *                                    chip boot the same ELF.
 *   0x08004000  sectors 1-3   48 KB  APP: the application, vector table first. The flash goal
 *                                    (<= 48 KB) is enforced here: a bigger image fails to link.
 *   0x08010000  sectors 4-11 960 KB  the update region of lp_port_flash_* (settings, staged images).
 */
ENTRY(lp_reset_handler)

MEMORY
{
    BOOT (rx)  : ORIGIN = 0x08000000, LENGTH = 16K
    APP  (rx)  : ORIGIN = 0x08004000, LENGTH = 48K
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

/* Space kept free for the main stack (and interrupt frames) at the top of RAM: the link fails
 * when .data + .bss leave less than this. */
STACK_SIZE = 4K;

SECTIONS
{
    .boot_stub :
    {
        KEEP(*(.boot_stub.vectors))
        KEEP(*(.boot_stub.text*))
    } > BOOT

    .text :
    {
        __app_vectors = .;
        KEEP(*(.isr_vector))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > APP

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > APP

    .data : ALIGN(4)
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > APP
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    .stack (NOLOAD) : ALIGN(8)
    {
        . = . + STACK_SIZE;
    } > RAM

    __stack_top = ORIGIN(RAM) + LENGTH(RAM);

    /DISCARD/ : { *(.ARM.attributes.discarded) }
}
