/* The bootloader of the STM32F405/407, linked for sectors 0-1 (BOOT, 32 KB: a bigger bootloader
 * fails to link). Its vector table comes first (the chip boots from it), then its signature at the fixed
 * address the application checks (stm32f4_memory.ld). */
ENTRY(lp_boot_reset_handler)

INCLUDE stm32f4_memory.ld

SECTIONS
{
    .text :
    {
        KEEP(*(.boot_vectors))
        . = LP_STM32_BOOT_SIGNATURE_OFFSET; /* an offset inside the section */
        __boot_signature_placed = .;
        KEEP(*(.boot_signature))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > BOOT
    ASSERT(ADDR(.text) == ORIGIN(BOOT), "the bootloader's vector table must open sector 0")
    ASSERT(__boot_signature_placed == lp_stm32_boot_signature_at, "the boot signature is not where the application looks")

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > BOOT

    .data : ALIGN(4)
    {
        __data_start = .;
        *(.ramfunc .ramfunc.*) /* LP_PORT_SCAN_CODE: code that runs from SRAM (firmware.mk) */
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > BOOT
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    .noinit (NOLOAD) :
    {
        KEEP(*(.noinit.boot_request))
    } > NOINIT
    ASSERT(lp_stm32_boot_request == ORIGIN(NOINIT), "the boot request must sit where the application writes it")

    .stack (NOLOAD) : ALIGN(8)
    {
        . = . + STACK_SIZE;
    } > RAM

    __stack_top = ORIGIN(RAM) + LENGTH(RAM);

    /DISCARD/ : { *(.ARM.attributes.discarded) }
}
