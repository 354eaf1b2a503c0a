/* TIM2 and TIM3: the state of one general-purpose timer (native_tim.c). */
#ifndef LP_NATIVE_TIM_H
#define LP_NATIVE_TIM_H

#include <stdint.h>

typedef struct {
    uint32_t mask;          /* the counter's width: 0xFFFFFFFF (TIM2), 0xFFFF (TIM3) */
    int irq_number;
    uint32_t cr1, cr2, smcr, dier, sr, ccmr[2], ccer;
    uint32_t psc, psc_active, arr, arr_active; /* preload, active */
    uint32_t ccr[4], ccr_active[4];
    uint8_t ref[4];         /* OCxREF kept by modes 000..011 */
    uint32_t dcr, dmar, or_;
    uint32_t cnt;           /* CNT, and the prescaler counter (phase) at CK_PSC edge `tick` */
    uint64_t phase, tick;
    uint64_t hz, epoch;     /* the CK_PSC grid: edge k at epoch + ceil(k / hz); hz 0: not yet seen */
    int8_t out_port[4], out_pin[4]; /* the pin a channel drives in its alternate function, -1: none */
} lp_tim;

#endif
