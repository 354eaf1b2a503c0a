/* The application of the STM32F405/407, linked for the slot at 0x0800C000 (the memory map, the
 * boot request and the bootloader's signature are in stm32f4_memory.ld). It runs the same when
 * the bootloader or a debugger starts it: its reset handler points VTOR at its own table. */
ENTRY(lp_reset_handler)

INCLUDE stm32f4_memory.ld

SECTIONS
{
    .text :
    {
        KEEP(*(.isr_vector))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > APP
    ASSERT(ADDR(.text) == lp_stm32_app_vectors, "the application's vector table must open the slot")

    .ARM.exidx :
    {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > APP

    .data : ALIGN(4)
    {
        __data_start = .;
        *(.ramfunc .ramfunc.*) /* LP_PORT_SCAN_CODE: code that runs from SRAM (firmware.mk) */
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

    .noinit (NOLOAD) :
    {
        KEEP(*(.noinit.boot_request))
    } > NOINIT
    ASSERT(lp_stm32_boot_request == ORIGIN(NOINIT), "the boot request must sit where the bootloader reads it")

    .stack (NOLOAD) : ALIGN(8)
    {
        . = . + STACK_SIZE;
    } > RAM

    __stack_top = ORIGIN(RAM) + LENGTH(RAM);

    /DISCARD/ : { *(.ARM.attributes.discarded) }
}
