/* What both programs need before and around main: .data and .bss set up, the fault handlers
 * (park with a record for a debugger), and the asserts (no printf is linked). */
#include <string.h>

#include "stm32f4_port.h"

extern uint32_t __data_start, __data_end, __data_load, __bss_start, __bss_end;

void lp_stm32_init_memory(void)
{
    memcpy(&__data_start, &__data_load, (size_t)((char *)&__data_end - (char *)&__data_start));
    memset(&__bss_start, 0, (size_t)((char *)&__bss_end - (char *)&__bss_start));
}

volatile lp_stm32_fault_record lp_stm32_last_fault;

void lp_stm32_default_handler(void)
{
    /* An interrupt that nothing enabled, or a fault: park here (a debugger shows it, and the
     * watchdog, once started, resets the board). */
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    lp_stm32_last_fault.ipsr = ipsr;
    for (;;) {
    }
}

void lp_stm32_hard_fault_handler(void)
{
    lp_stm32_last_fault.cfsr = *(volatile uint32_t *)0xE000ED28u;
    lp_stm32_last_fault.hfsr = *(volatile uint32_t *)0xE000ED2Cu;
    lp_stm32_default_handler();
}

/* The asserts of the core and the bootloader: park with the location for a debugger. */
volatile const char *lp_stm32_assert_file;
volatile int lp_stm32_assert_line;

__attribute__((noreturn)) void __assert_func(const char *file, int line, const char *func, const char *expr)
{
    (void)func;
    (void)expr;
    __asm__ volatile("cpsid i");
    lp_stm32_assert_file = file;
    lp_stm32_assert_line = line;
    for (;;) {
    }
}
