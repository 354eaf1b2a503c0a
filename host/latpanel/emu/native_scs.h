/* The System Control Space (0xE000E000, 4 KB): SysTick, the NVIC and the SCB registers, the state
 * of native_scs.c. Exception numbers throughout: 1 Reset, 2 NMI, 3 HardFault, 4..15 system
 * exceptions (11 SVCall, 14 PendSV, 15 SysTick), 16 + n IRQ n (n < LP_IRQ_LINES). */
#ifndef LP_NATIVE_SCS_H
#define LP_NATIVE_SCS_H

#include <stdint.h>

#define LP_IRQ_LINES 82 /* RM0090 table 61 (STM32F405/407) */
#define LP_EXCEPTION_NUMBERS (16 + LP_IRQ_LINES)

/* One bit per exception number (bit k of w[k / 64]): the pending test scans only the set bits. */
typedef struct {
    uint64_t w[2];
} lp_scs_set;

typedef struct {
    lp_scs_set enabled; /* ISER/ICER (IRQs only) */
    lp_scs_set latched; /* pending by a rising level, ISPR, STIR, ICSR or SysTick; cleared when taken */
    lp_scs_set level;   /* the line is asserted */
    lp_scs_set active;
    uint8_t priority[LP_EXCEPTION_NUMBERS]; /* as written, the upper 4 bits kept */
    uint32_t vtor, prigroup, ccr, scr, shcsr, cpacr, fpccr;
    /* SysTick: CSR bits 0..2, RVR, the value at tick 0 of the current counting run and its start */
    uint32_t st_csr, st_reload, st_start_value;
    uint64_t st_start_ps;
    uint64_t st_seen_hits; /* 1 -> 0 steps of this run already seen (COUNTFLAG set, SysTick pended) */
    uint32_t st_countflag;
} lp_scs;

#endif
