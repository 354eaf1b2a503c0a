/* Exceptions as the ARMv7-M Architecture Reference Manual specifies them (B1.5), which Unicorn
 * leaves to the machine for want of an NVIC: the pending exception of highest priority whose group
 * priority beats the current execution priority (B1.5.4: active exceptions, PRIMASK, BASEPRI) is
 * entered (B1.5.6) by stacking r0-r3, r12, lr, the return address and xPSR on the current stack
 * (8-byte aligned, xPSR bit 9 recording the padding), LR = EXC_RETURN, IPSR = the exception number,
 * PC = the vector read through VTOR; 12 cycles (Cortex-M4 TRM 3.3.1). Unicorn reports an EXC_RETURN
 * branch as interrupt 8 (EXCP_EXCEPTION_EXIT); the hook here unstacks (B1.5.8, 10 cycles) and the run
 * goes on at the return address (Unicorn follows a PC written in a hook), or stops to tail-chain
 * when another exception is due. The firmware uses no floating point: a CONTROL.FPCA set at entry
 * (an extended frame) stops the machine.
 *
 * The instructions the machine must see run (latpanel/emu/machine.py finds them in the code): after
 * CPSIE i or an MSR to PRIMASK/BASEPRI a pending exception held back may be due at once (the run
 * stops there); a WFI notes where it resumes, so that the machine knows the CPU went to sleep
 * (B1.5.19). These were Python hooks: each cost about 20 us of the host's time, several times per
 * scan step. */
#include <stdio.h>
#include <string.h>

#include "native.h"

#define EXC_RETURN_EXIT 8u /* Unicorn's (QEMU's) EXCP_EXCEPTION_EXIT */
#define XPSR_PADDED (1u << 9)
#define ENTRY_CYCLES 12u
#define RETURN_CYCLES 10u

void lp_counter_enter(void *counter, uint64_t exception);
void lp_counter_charge(void *counter, uint64_t cycles, uint64_t exception);

void lp_cpu_setup(lp_native *n, void *uc, void *reg_read_batch, void *reg_write_batch, void *mem_read,
                  void *mem_write, void *emu_stop, void *counter, const int *regs)
{
    lp_cpu *c = &n->cpu;
    c->uc = uc;
    /* function pointers from the engine's library, passed as data by ctypes */
    memcpy(&c->reg_read_batch, &reg_read_batch, sizeof reg_read_batch);
    memcpy(&c->reg_write_batch, &reg_write_batch, sizeof reg_write_batch);
    memcpy(&c->mem_read, &mem_read, sizeof mem_read);
    memcpy(&c->mem_write, &mem_write, sizeof mem_write);
    memcpy(&c->emu_stop, &emu_stop, sizeof emu_stop);
    c->counter = counter;
    memcpy(c->reg, regs, sizeof c->reg);
    c->wfi_resume = LP_NEVER;
}

/* The System Control Space is there: exceptions can be pending from now on. */
void lp_cpu_attach(lp_native *n) { n->cpu.attached = 1; }

void lp_cpu_reset(lp_native *n)
{
    n->cpu.depth = 0;
    n->cpu.wfi_resume = LP_NEVER;
}

/* ---- registers and memory */

static int regs(lp_native *n, int write, const int *which, uint32_t *values, int count)
{
    lp_cpu *c = &n->cpu;
    int ids[LP_REGS];
    uint64_t slots[LP_REGS]; /* every Cortex-M register is 32 bits; 8-byte slots, zeroed */
    void *pointers[LP_REGS];
    for (int i = 0; i < count; i++) {
        ids[i] = c->reg[which[i]];
        slots[i] = write ? values[i] : 0u;
        pointers[i] = &slots[i];
    }
    int status = write ? c->reg_write_batch(c->uc, ids, pointers, count) : c->reg_read_batch(c->uc, ids, pointers, count);
    if (!write) {
        for (int i = 0; i < count; i++) {
            values[i] = (uint32_t)slots[i];
        }
    }
    return status;
}

/* What a bus master other than the CPU (exception entry and return) reads and writes: the SRAM
 * array directly, elsewhere through Unicorn. */
static int memory(lp_native *n, int write, uint32_t address, void *bytes, uint32_t size)
{
    lp_native_shared *s = &n->s;
    if (s->sram != NULL && address >= s->sram_base && address + (uint64_t)size <= s->sram_base + s->sram_size) {
        uint8_t *at = s->sram + (address - s->sram_base);
        if (write) {
            memcpy(at, bytes, size);
        } else {
            memcpy(bytes, at, size);
        }
        return 0;
    }
    return write ? n->cpu.mem_write(n->cpu.uc, address, bytes, size) : n->cpu.mem_read(n->cpu.uc, address, bytes, size);
}

static uint32_t read32(lp_native *n, uint32_t address)
{
    lp_native_shared *s = &n->s;
    uint32_t offset = address >= s->flash_base ? address - (uint32_t)s->flash_base : address;
    uint32_t v = 0;
    if ((uint64_t)offset + 4u <= s->flash_size) { /* flash and its alias at 0: the array (vectors) */
        memcpy(&v, s->flash + offset, 4);
    } else if (memory(n, 0, address, &v, 4) != 0) {
        lp_fault(n, "exception entry: the vector table is not in memory");
    }
    return v;
}

static void stop(lp_native *n)
{
    lp_stop_soon(n);
    n->cpu.emu_stop(n->cpu.uc);
}

/* ---- priorities */

/* B1.5.4: the most urgent of the active exceptions' group priorities, PRIMASK (0; not with
 * with_primask = 0) and BASEPRI; 256 when nothing boosts it (thread mode). */
static int execution_priority(lp_native *n, int with_primask)
{
    int prio = 256;
    for (uint32_t i = 0; i < n->cpu.depth; i++) {
        int p = lp_nvic_group_priority(n, (int)n->cpu.active_number[i]);
        prio = p < prio ? p : prio;
    }
    static const int masks[2] = {LP_BASEPRI, LP_PRIMASK};
    uint32_t v[2];
    regs(n, 0, masks, v, 2);
    uint32_t basepri = v[0] & 0xFFu;
    if (basepri) {
        int p = lp_nvic_group_priority_of(n, basepri);
        prio = p < prio ? p : prio;
    }
    if (with_primask && v[1] & 1u && prio > 0) {
        prio = 0;
    }
    return prio;
}

/* A WFI ends (B1.5.19): an exception is pending that would preempt with PRIMASK 0. */
int lp_cpu_wakes(lp_native *n)
{
    if (!n->cpu.attached || !lp_nvic_anything_pending(n)) {
        return 0;
    }
    int number = lp_nvic_highest_pending(n);
    return number >= 0 && lp_nvic_group_priority(n, number) < execution_priority(n, 0);
}

/* The pending exception that may preempt now (B1.5.6), -1: none. */
int lp_cpu_exception_due(lp_native *n)
{
    if (!n->cpu.attached || !lp_nvic_anything_pending(n)) {
        return -1;
    }
    int number = lp_nvic_highest_pending(n);
    if (number < 0 || lp_nvic_group_priority(n, number) >= execution_priority(n, 1)) {
        return -1;
    }
    return number;
}

/* ---- entry and return */

/* 1 when entered, 0 when the entry failed (a fault reported: the machine stops). */
static int enter(lp_native *n, int number)
{
    lp_cpu *c = &n->cpu;
    static const int state[] = {LP_R0, LP_R1, LP_R2, LP_R3, LP_R12, LP_LR, LP_PC, LP_XPSR, LP_CONTROL, LP_MSP, LP_PSP};
    uint32_t v[11];
    regs(n, 0, state, v, 11);
    uint32_t control = v[8], msp = v[9], psp = v[10];
    if (control & 4u) {
        lp_fault(n, "the firmware used the FPU (CONTROL.FPCA set): extended frames are not modelled");
        return 0;
    }
    if (c->depth >= LP_NESTING) {
        lp_fault(n, "exception entry: more exceptions active at once than the machine keeps");
        return 0;
    }
    int handler_mode = c->depth > 0;
    int on_psp = !handler_mode && (control & 2u);
    uint32_t sp = on_psp ? psp : msp;
    uint32_t pad = sp & 4u;
    sp = (sp - 32u) & ~7u;
    uint32_t frame[8] = {v[0], v[1], v[2], v[3], v[4], v[5], v[6], (v[7] & ~XPSR_PADDED) | (pad ? XPSR_PADDED : 0u)};
    if (memory(n, 1, sp, frame, sizeof frame) != 0) {
        lp_fault(n, "exception entry: the stack is not in memory");
        return 0;
    }
    uint32_t exc_return = handler_mode ? 0xFFFFFFF1u : (on_psp ? 0xFFFFFFFDu : 0xFFFFFFF9u);
    c->active_number[c->depth] = (uint32_t)number;
    c->active_return[c->depth] = exc_return;
    c->depth++;
    lp_nvic_activate(n, number);
    c->exceptions_taken++;
    uint32_t vector = read32(n, lp_scs_vtor(n) + 4u * (uint32_t)number);
    if (on_psp) {
        static const int to[] = {LP_PSP, LP_IPSR, LP_LR, LP_PC};
        uint32_t w[] = {sp, (uint32_t)number, exc_return, vector | 1u};
        regs(n, 1, to, w, 4);
    } else {
        static const int to[] = {LP_MSP, LP_IPSR, LP_LR, LP_SP, LP_PC};
        uint32_t w[] = {sp, (uint32_t)number, exc_return, sp, vector | 1u};
        regs(n, 1, to, w, 5);
    }
    lp_counter_enter(c->counter, (uint64_t)number);
    lp_counter_charge(c->counter, ENTRY_CYCLES, (uint64_t)number); /* the handler's */
    lp_now(n);
    return 1;
}

/* Enter the pending exception that may preempt now: 1 if one was entered. */
int lp_cpu_take_pending(lp_native *n)
{
    int number = lp_cpu_exception_due(n);
    if (number < 0) {
        return 0;
    }
    return enter(n, number);
}

/* 1 when returned, 0 when the return failed (a fault reported). */
static int exception_return(lp_native *n)
{
    lp_cpu *c = &n->cpu;
    if (c->depth == 0) {
        lp_fault(n, "exception return with no active exception");
        return 0;
    }
    c->depth--;
    uint32_t number = c->active_number[c->depth], exc_return = c->active_return[c->depth];
    lp_nvic_deactivate(n, (int)number);
    lp_counter_charge(c->counter, RETURN_CYCLES, number); /* the returning handler's */
    lp_now(n);
    uint32_t now_active = c->depth ? c->active_number[c->depth - 1u] : 0u;
    lp_counter_enter(c->counter, now_active);
    int to_psp = (exc_return & 0xFu) == 0xDu;
    static const int sps[] = {LP_MSP, LP_PSP};
    uint32_t sp2[2];
    regs(n, 0, sps, sp2, 2);
    uint32_t sp = to_psp ? sp2[1] : sp2[0];
    uint32_t frame[8];
    if (memory(n, 0, sp, frame, sizeof frame) != 0) {
        lp_fault(n, "exception return: the stack is not in memory");
        return 0;
    }
    sp += 32u + (frame[7] & XPSR_PADDED ? 4u : 0u);
    if (to_psp) {
        static const int to[] = {LP_R0, LP_R1, LP_R2, LP_R3, LP_R12, LP_LR, LP_PSP, LP_XPSR, LP_IPSR, LP_PC};
        uint32_t w[] = {frame[0], frame[1], frame[2], frame[3], frame[4], frame[5], sp, frame[7] & ~XPSR_PADDED,
                        now_active, frame[6] | 1u};
        regs(n, 1, to, w, 10);
    } else {
        static const int to[] = {LP_R0, LP_R1, LP_R2, LP_R3, LP_R12, LP_LR, LP_MSP, LP_XPSR, LP_IPSR, LP_SP, LP_PC};
        uint32_t w[] = {frame[0], frame[1], frame[2], frame[3], frame[4], frame[5], sp, frame[7] & ~XPSR_PADDED,
                        now_active, sp, frame[6] | 1u};
        regs(n, 1, to, w, 11);
    }
    return 1;
}

/* ---- the hooks (unicorn.h: uc_cb_hookintr_t, uc_cb_hookcode_t) */

void lp_cpu_interrupt_hook(void *uc, uint32_t intno, void *user)
{
    (void)uc;
    lp_native *n = user;
    lp_now(n);
    if (intno == EXC_RETURN_EXIT) {
        /* the run goes on at the return address unless an exception is due now: a tail-chain, or
         * one the returning handler held off */
        if (exception_return(n) && lp_cpu_exception_due(n) < 0) {
            return;
        }
    } else {
        static const int pc_reg[] = {LP_PC};
        uint32_t pc = 0;
        regs(n, 0, pc_reg, &pc, 1);
        char message[80];
        snprintf(message, sizeof message, "CPU exception %u at pc 0x%08x", (unsigned)intno, (unsigned)pc);
        lp_fault(n, message);
    }
    stop(n);
}

void lp_cpu_unmask_hook(void *uc, uint64_t address, uint32_t size, void *user)
{
    (void)uc;
    (void)address;
    (void)size;
    lp_native *n = user;
    lp_now(n);
    if (n->cpu.attached && lp_nvic_highest_pending(n) >= 0) {
        stop(n);
    }
}

void lp_cpu_wfi_hook(void *uc, uint64_t address, uint32_t size, void *user)
{
    (void)uc;
    lp_native *n = user;
    n->cpu.wfi_resume = address + size;
}

uint64_t lp_cpu_wfi_resume(lp_native *n) { return n->cpu.wfi_resume; }
void lp_cpu_clear_wfi(lp_native *n) { n->cpu.wfi_resume = LP_NEVER; }
uint64_t lp_cpu_exceptions_taken(lp_native *n) { return n->cpu.exceptions_taken; }

/* An interrupt line of a Python model (latpanel.emu.bus.Irq) */
void lp_cpu_irq(lp_native *n, int number, int level)
{
    lp_nvic_level(n, 16 + number, level);
    if (level) { /* a line going low pends nothing: the run goes on */
        lp_stop_soon(n);
    }
}
