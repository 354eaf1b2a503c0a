/* IWDG, the independent watchdog: the state of native_iwdg.c. */
#ifndef LP_NATIVE_IWDG_H
#define LP_NATIVE_IWDG_H

#include <stdint.h>

typedef struct {
    uint32_t pr, rlr;             /* what the counter uses */
    uint32_t pending[2];          /* PR, RLR written and not yet in the LSI domain (SR.PVU, SR.RVU) */
    uint64_t pending_at[2];
    uint32_t pending_value[2];
    uint32_t unlocked, running;
    uint64_t t0;                  /* the counter had value c0 at t0, counting down */
    uint32_t c0;
} lp_iwdg;

#endif
