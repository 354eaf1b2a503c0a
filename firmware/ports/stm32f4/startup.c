/* Startup for the STM32F405/407: the reset stub in the boot sector, the application's vector
 * table at 0x08004000, the reset handler (FPU on, .data copied, .bss zeroed, main) and the
 * fault handlers. See stm32f4.ld for the memory map. */
#include <stdint.h>
#include <string.h>

#include "stm32f4_port.h"
#include "stm32f4_regs.h"

typedef void (*vector)(void);

extern uint32_t __stack_top, __app_vectors, __data_start, __data_end, __data_load, __bss_start, __bss_end;
int main(void);

/* ---- reset stub: sector 0, until a bootloader takes its place ----
 * Takes the application's initial SP and reset vector from its table, points VTOR at that table
 * and jumps. A future bootloader does the same after checking the image. */
__attribute__((naked, noreturn, section(".boot_stub.text"))) static void boot_stub_reset(void)
{
    __asm__ volatile(
        "ldr r0, =__app_vectors\n"
        "ldr r1, =0xE000ED08\n" /* SCB->VTOR */
        "str r0, [r1]\n"
        "dsb\n"
        "isb\n"
        "ldr r1, [r0]\n"
        "msr msp, r1\n"
        "ldr r1, [r0, #4]\n"
        "bx r1\n"
        ".ltorg\n");
}

__attribute__((naked, noreturn, section(".boot_stub.text"))) static void boot_stub_fault(void)
{
    __asm__ volatile("b .\n");
}

/* SP, reset, then NMI … SysTick: every fault before the jump parks in boot_stub_fault. */
__attribute__((used, section(".boot_stub.vectors"))) static const vector boot_stub_vectors[16] = {
    (vector)&__stack_top, boot_stub_reset,
    [2 ... 15] = boot_stub_fault,
};

/* ---- application ---- */

volatile lp_stm32_fault_record lp_stm32_last_fault;

static void default_handler(void)
{
    /* An interrupt that nothing enabled, or a fault: park here (a debugger shows it, and the
     * watchdog, once the core kicks it, resets the board). */
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    lp_stm32_last_fault.ipsr = ipsr;
    for (;;) {
    }
}

static void hard_fault_handler(void)
{
    lp_stm32_last_fault.cfsr = *(volatile uint32_t *)0xE000ED28u;
    lp_stm32_last_fault.hfsr = *(volatile uint32_t *)0xE000ED2Cu;
    default_handler();
}

__attribute__((noreturn)) void lp_reset_handler(void)
{
    SCB->VTOR = (uint32_t)&__app_vectors; /* whoever jumped here (stub, bootloader, debugger) */
    SCB_CPACR |= 0xFu << 20;              /* CP10, CP11: full access to the FPU (hard-float ABI) */
    dsb_isb();
    memcpy(&__data_start, &__data_load, (size_t)((char *)&__data_end - (char *)&__data_start));
    memset(&__bss_start, 0, (size_t)((char *)&__bss_end - (char *)&__bss_start));
    main();
    for (;;) {
    }
}

#define IRQ(n) (16 + (n))
#define VECTORS (16 + 82) /* STM32F405/407: 82 interrupts */

__attribute__((used, section(".isr_vector"))) const vector lp_vectors[VECTORS] = {
    (vector)&__stack_top,
    lp_reset_handler,
    [2] = default_handler,          /* NMI */
    [3] = hard_fault_handler,
    [4 ... 6] = hard_fault_handler, /* MemManage, BusFault, UsageFault */
    [7 ... 14] = default_handler,   /* reserved, SVCall, debug monitor, PendSV */
    [15] = lp_stm32_systick_irq,    /* the scan clock when emulated (port.c) */
    [IRQ(0) ... IRQ(IRQ_TIM3) - 1] = default_handler,
    [IRQ(IRQ_TIM3)] = lp_stm32_tim3_irq,
    [IRQ(IRQ_TIM3) + 1 ... IRQ(IRQ_USART1) - 1] = default_handler,
    [IRQ(IRQ_USART1)] = lp_stm32_usart1_irq,
    [IRQ(IRQ_USART1) + 1 ... VECTORS - 1] = default_handler,
};
