/* The application's vector table (the first words of the slot, 0x0800C000) and reset handler.
 * The bootloader (boot_main.c) jumps here with its VTOR set; a debugger may too. */
#include <stdint.h>

#include "stm32f4_port.h"
#include "stm32f4_regs.h"
#include "usb_otg_fs_regs.h"

typedef void (*vector)(void);

extern uint32_t __stack_top;
int main(void);

__attribute__((noreturn)) void lp_reset_handler(void)
{
    SCB->VTOR = (uint32_t)lp_stm32_app_vectors; /* whoever jumped here (bootloader, debugger) */
    SCB_CPACR |= 0xFu << 20;                    /* CP10, CP11: full access to the FPU (hard-float ABI) */
    dsb_isb();
    lp_stm32_init_memory();
    main();
    for (;;) {
    }
}

#define IRQ(n) (16 + (n))
#define VECTORS (16 + 82) /* STM32F405/407: 82 interrupts */

/* The linker script places .isr_vector first in the slot and names its start
 * lp_stm32_app_vectors. */
__attribute__((used, section(".isr_vector"))) const vector lp_vectors[VECTORS] = {
    (vector)&__stack_top,
    lp_reset_handler,
    [2] = lp_stm32_default_handler,          /* NMI */
    [3] = lp_stm32_hard_fault_handler,
    [4 ... 6] = lp_stm32_hard_fault_handler, /* MemManage, BusFault, UsageFault */
    [7 ... 14] = lp_stm32_default_handler,   /* reserved, SVCall, debug monitor, PendSV */
    [15] = lp_stm32_systick_irq,             /* the scan clock when emulated (drive.c) */
    [IRQ(0) ... IRQ(IRQ_TIM3) - 1] = lp_stm32_default_handler,
    [IRQ(IRQ_TIM3)] = lp_stm32_tim3_irq,
    [IRQ(IRQ_TIM3) + 1 ... IRQ(IRQ_USART1) - 1] = lp_stm32_default_handler,
    [IRQ(IRQ_USART1)] = lp_stm32_usart1_irq,
    [IRQ(IRQ_USART1) + 1 ... IRQ(IRQ_OTG_FS) - 1] = lp_stm32_default_handler,
    [IRQ(IRQ_OTG_FS)] = lp_stm32_otg_fs_irq, /* wakes the main loop (usb_otg_fs.c) */
    [IRQ(IRQ_OTG_FS) + 1 ... VECTORS - 1] = lp_stm32_default_handler,
};
