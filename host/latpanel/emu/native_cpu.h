/* Exception entry and return, and the instructions the machine must see run: the state of
 * native_cpu.c. */
#ifndef LP_NATIVE_CPU_H
#define LP_NATIVE_CPU_H

#include <stdint.h>

#define LP_NESTING 64 /* active exceptions at once: more than the 16 priority levels allow */

/* Unicorn's register ids, in this order (set by the machine) */
enum { LP_R0, LP_R1, LP_R2, LP_R3, LP_R12, LP_LR, LP_PC, LP_XPSR, LP_CONTROL, LP_MSP, LP_PSP, LP_SP, LP_IPSR,
       LP_BASEPRI, LP_PRIMASK, LP_REGS };

typedef struct {
    void *uc; /* unicorn.h's engine and the calls used on it */
    int (*reg_read_batch)(void *uc, const int *regs, void *const *values, int count);
    int (*reg_write_batch)(void *uc, const int *regs, void *const *values, int count);
    int (*mem_read)(void *uc, uint64_t address, void *bytes, uint64_t size);
    int (*mem_write)(void *uc, uint64_t address, const void *bytes, uint64_t size);
    int (*emu_stop)(void *uc);
    void *counter; /* block_counter.c's lp_block_counter */
    int reg[LP_REGS];
    int attached;  /* the System Control Space is there (without it nothing is ever pending) */
    uint32_t depth;
    uint32_t active_number[LP_NESTING], active_return[LP_NESTING]; /* and their EXC_RETURN */
    uint64_t exceptions_taken;
    uint64_t wfi_resume; /* the address after the last WFI that ran (LP_NEVER: none since cleared) */
} lp_cpu;

#endif
