/* A tiny Cortex-M4 program for the machine's tests (tests/test_emu_machine.py): exercises exception
 * entry and return, preemption by priority, tail-chaining, PRIMASK, SysTick, WFI, SYSRESETREQ. Results
 * go to fixed RAM words the test reads. Built with arm-none-eabi-gcc at test time. */
#include <stdint.h>

#define REG(a) (*(volatile uint32_t *)(a))
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER0 REG(0xE000E100u)
#define NVIC_ISPR0 REG(0xE000E200u)
#define NVIC_IPR ((volatile uint8_t *)0xE000E400u)
#define SCB_ICSR REG(0xE000ED04u)
#define SCB_VTOR REG(0xE000ED08u)
#define SCB_AIRCR REG(0xE000ED0Cu)
#define SHPR3_SYSTICK (*(volatile uint8_t *)0xE000ED23u)

/* results, at the start of RAM (the test reads them) */
struct results {
    uint32_t magic, systicks, order[8], order_n, nested_seen, sp_restored, r4_kept, resets, done;
    uint32_t wfi_woke_masked, wfi_taken_at_cpsie, wfi_wakes;
};
#define RESULTS ((volatile struct results *)0x20000000u)

extern uint32_t stack_top;
void reset_handler(void);
void systick_handler(void);
void irq0_handler(void);
void irq1_handler(void);
void default_handler(void);

__attribute__((section(".vectors"), used)) void (*const vectors[16 + 2])(void) = {
    (void (*)(void))&stack_top, reset_handler, default_handler, default_handler, default_handler,
    default_handler, default_handler, 0, 0, 0, 0, default_handler, default_handler, 0, default_handler,
    systick_handler, irq0_handler, irq1_handler,
};

static void note(uint32_t what)
{
    uint32_t n = RESULTS->order_n;
    if (n < 8u) {
        RESULTS->order[n] = what;
        RESULTS->order_n = n + 1u;
    }
}

void default_handler(void)
{
    for (;;) {
    }
}

void systick_handler(void)
{
    RESULTS->systicks++;
}

/* IRQ0 (low priority) pends IRQ1 (high priority): IRQ1 must preempt it at once */
void irq0_handler(void)
{
    note(10);
    NVIC_ISPR0 = 1u << 1;
    __asm__ volatile("dsb\n isb");
    note(11);
}

void irq1_handler(void)
{
    note(20);
    if (RESULTS->order_n >= 2u && RESULTS->order[RESULTS->order_n - 2u] == 10u) {
        RESULTS->nested_seen = 1;
    }
}

void reset_handler(void)
{
    volatile struct results *r = RESULTS;
    if (r->magic == 0x5EC0DEu) { /* second boot, after SYSRESETREQ: RAM kept */
        r->resets++;
        r->done = 2;
        for (;;) {
        }
    }
    r->magic = 0x5EC0DEu;
    r->systicks = 0;
    r->order_n = 0;
    r->nested_seen = 0;
    r->resets = 0;
    r->done = 0;
    r->wfi_woke_masked = r->wfi_taken_at_cpsie = r->wfi_wakes = 0;
    SCB_VTOR = 0x08000000u;

    /* preemption: IRQ0 priority 0xC0, IRQ1 priority 0x40 */
    NVIC_IPR[0] = 0xC0;
    NVIC_IPR[1] = 0x40;
    NVIC_ISER0 = 3u;
    uint32_t sp_before, sp_after;
    register uint32_t r4 __asm__("r4") = 0xA5A5A5A5u;
    __asm__ volatile("mov %0, sp" : "=r"(sp_before));
    NVIC_ISPR0 = 1u << 0;
    __asm__ volatile("dsb\n isb" : "+r"(r4));
    __asm__ volatile("mov %0, sp" : "=r"(sp_after));
    note(1);
    r->sp_restored = sp_before == sp_after;
    r->r4_kept = r4 == 0xA5A5A5A5u;

    /* PRIMASK: a pending IRQ waits until it is cleared */
    __asm__ volatile("cpsid i");
    NVIC_ISPR0 = 1u << 1;
    __asm__ volatile("dsb\n isb");
    note(2);
    __asm__ volatile("cpsie i");
    __asm__ volatile("dsb\n isb");
    note(3);

    /* SysTick: 1000-cycle period, count 5 interrupts */
    SHPR3_SYSTICK = 0x80;
    SYST_RVR = 999u;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* processor clock, interrupt, enable */
    while (r->systicks < 5u) {
    }

    /* WFI: sleeps until the next SysTick. With PRIMASK set the pending SysTick still wakes it
     * (B1.5.19), but its handler runs only at the CPSIE. Then five plain WFIs, five wakes. */
    uint32_t before = r->systicks;
    __asm__ volatile("cpsid i");
    __asm__ volatile("dsb\n wfi" ::: "memory");
    r->wfi_woke_masked = r->systicks == before;
    __asm__ volatile("cpsie i");
    __asm__ volatile("dsb\n isb");
    r->wfi_taken_at_cpsie = r->systicks == before + 1u;
    for (unsigned k = 0; k < 5u; k++) {
        __asm__ volatile("wfi" ::: "memory");
    }
    r->wfi_wakes = r->systicks - before;
    SYST_CSR = 0;
    r->done = 1;
    SCB_AIRCR = 0x05FA0000u | (1u << 2);
    for (;;) {
    }
}
