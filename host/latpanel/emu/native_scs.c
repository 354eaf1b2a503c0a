/* The Cortex-M4's System Control Space at 0xE000E000, which Unicorn does not model: SysTick, the
 * NVIC and the SCB registers the firmware uses, after the ARMv7-M Architecture Reference Manual
 * (B3.2 SCB, B3.3 SysTick, B3.4 NVIC) and RM0090 10.1 (the STM32F4 implements 4 priority bits and
 * 82 interrupt lines). The state is n->scs (native_scs.h); the machine's exception entry and return
 * (native_cpu.c) ask it what is pending and at which priority.
 *
 * Pending state: an interrupt line is level-sensitive (a peripheral's request stays asserted while
 * its flag and enable are set); an IRQ is pending while it is latched (set by a rising level, ISPR or
 * STIR, cleared by ICPR or by being taken) or while its line is asserted and it is not active, so a
 * request still asserted when the handler returns is taken again (B3.4.1). Only a latched or
 * asserted number can be pending, so the search for the highest pending one scans the set bits of
 * (latched | level) and not all 98 numbers: it runs several times per interrupt.
 *
 * SysTick (B3.3) counts down at HCLK (CLKSOURCE = 1) or HCLK / 8 from the value it had when it was
 * started, reloading RVR after reaching 0; CVR and the 1 -> 0 steps (each sets COUNTFLAG and, with
 * TICKINT, pends SysTick) are computed from emulated time, not counted. COUNTFLAG clears when CSR
 * is read (B3.3.3); any write to CVR clears it and the counter (B3.3.4).
 *
 * Priorities: IPR (0x400..) and SHPR (0xD18..) are byte-addressable; the group priority is the
 * priority with the subpriority bits of AIRCR.PRIGROUP cleared (B3.2.6, B1.5.4). Reset, NMI and
 * HardFault have the fixed priorities -3, -2, -1. AIRCR writes need VECTKEY; SYSRESETREQ asks the
 * machine for a system reset (n->s.system_reset). */
#include <stddef.h>

#include "native.h"

#define SYSTICK 15
#define PENDSV 14

#define CPUID 0x410FC241u        /* Cortex-M4 r0p1 (Cortex-M4 TRM 4.3.1) */
#define PRIORITY_MASK 0xF0u      /* RM0090 10.1.1: 4 priority bits, the upper ones */
#define CCR_RESET 0x200u         /* STKALIGN (B3.2.8; Cortex-M4 reset value) */
#define FPCCR_RESET 0xC0000000u  /* ASPEN | LSPEN (B3.2.20 / Cortex-M4 TRM) */
#define VTOR_MASK 0xFFFFFF80u
#define VECTKEY 0x05FAu
#define AIRCR_READ_KEY 0xFA050000u /* VECTKEYSTAT */
#define AIRCR_SYSRESETREQ 4u

#define CSR_ENABLE 1u
#define CSR_TICKINT 2u
#define CSR_CLKSOURCE 4u
#define RVR_MASK 0x00FFFFFFu

#define ICSR_PENDSTCLR (1u << 25)
#define ICSR_PENDSTSET (1u << 26)
#define ICSR_PENDSVCLR (1u << 27)
#define ICSR_PENDSVSET (1u << 28)
#define ICSR_ISRPENDING (1u << 22)

#define DEFAULT_HCLK_HZ 16000000u /* the HSI, when the machine has no clock tree */

static lp_scs *scs(lp_native *n) { return &n->scs; }

/* ---- sets of exception numbers */

static int valid(int number) { return number >= 0 && number < LP_EXCEPTION_NUMBERS; }

static int has(const lp_scs_set *s, int number) { return (int)((s->w[number >> 6] >> (number & 63)) & 1u); }

static void put(lp_scs_set *s, int number, int on)
{
    uint64_t bit = 1ull << (number & 63);
    s->w[number >> 6] = on ? s->w[number >> 6] | bit : s->w[number >> 6] & ~bit;
}

/* The lowest number in s at or after `from`, -1 when none. */
static int next_in(const lp_scs_set *s, int from)
{
    for (int i = from >> 6; i < 2; i++) {
        uint64_t w = s->w[i];
        if (i == from >> 6) {
            w &= ~0ull << (from & 63);
        }
        if (w != 0) {
            return i * 64 + __builtin_ctzll(w);
        }
    }
    return -1;
}

/* Bits 0..31 of a register whose bit 0 is exception number `first` (numbers past the last read 0). */
static uint32_t field(const lp_scs_set *s, int first)
{
    uint32_t v = 0;
    for (int i = 0; i < 32 && first + i < LP_EXCEPTION_NUMBERS; i++) {
        v |= (uint32_t)has(s, first + i) << i;
    }
    return v;
}

/* Each number whose bit is set in `word` (bit 0: `first`) put into s or taken out of it. */
static void put_field(lp_scs_set *s, int first, uint32_t word, int on)
{
    for (int i = 0; i < 32 && first + i < LP_EXCEPTION_NUMBERS; i++) {
        if ((word >> i) & 1u) {
            put(s, first + i, on);
        }
    }
}

/* The numbers that may be pending: latched system exceptions from NMI on (Reset's latch is never
 * looked at, as in the Python model), latched IRQs, and every asserted line. */
static lp_scs_set candidates(const lp_scs *c)
{
    lp_scs_set s = {{(c->latched.w[0] & ~3ull) | c->level.w[0], c->latched.w[1] | c->level.w[1]}};
    return s;
}

/* ---- priorities and pending */

int lp_nvic_group_priority_of(lp_native *n, uint32_t priority)
{
    uint32_t mask = ~((2u << scs(n)->prigroup) - 1u) & 0xFFu;
    return (int)(priority & mask);
}

int lp_nvic_group_priority(lp_native *n, int number)
{
    switch (number) {
    case 1: return -3; /* Reset */
    case 2: return -2; /* NMI */
    case 3: return -1; /* HardFault */
    default: return valid(number) ? lp_nvic_group_priority_of(n, scs(n)->priority[number]) : 0;
    }
}

static int is_pending(const lp_scs *c, int number)
{
    return has(&c->latched, number) || (has(&c->level, number) && !has(&c->active, number));
}

static int can_take(const lp_scs *c, int number)
{
    if (number >= 16) {
        return has(&c->enabled, number);
    }
    if (number >= 4 && number <= 6) { /* MemManage, BusFault, UsageFault: SHCSR's enables */
        return (int)((c->shcsr >> (12 + number)) & 1u);
    }
    return 1;
}

static void latch(lp_scs *c, int number, int state) { put(&c->latched, number, state); }

/* The pending, takeable number of the lowest group priority (the lowest number among equals). */
static int highest_pending(lp_native *n)
{
    lp_scs *c = scs(n);
    lp_scs_set s = candidates(c);
    int best = -1, best_priority = 0;
    for (int number = next_in(&s, 0); number >= 0; number = next_in(&s, number + 1)) {
        if (is_pending(c, number) && can_take(c, number)) {
            int priority = lp_nvic_group_priority(n, number);
            if (best < 0 || priority < best_priority) {
                best = number;
                best_priority = priority;
            }
        }
    }
    return best;
}

int lp_nvic_anything_pending(lp_native *n)
{
    lp_scs_advance(n, lp_now(n)); /* SysTick may have counted to 0 since */
    lp_scs_set s = candidates(scs(n));
    return (s.w[0] | s.w[1]) != 0;
}

int lp_nvic_highest_pending(lp_native *n)
{
    lp_scs_advance(n, lp_now(n));
    return highest_pending(n);
}

void lp_nvic_activate(lp_native *n, int number)
{
    if (valid(number)) {
        latch(scs(n), number, 0);
        put(&scs(n)->active, number, 1);
    }
}

void lp_nvic_deactivate(lp_native *n, int number)
{
    if (valid(number)) {
        put(&scs(n)->active, number, 0);
    }
}

void lp_nvic_level(lp_native *n, int number, int level)
{
    lp_scs *c = scs(n);
    if (!valid(number)) {
        return;
    }
    level = level != 0;
    if (level && !has(&c->level, number)) { /* a rising level latches the request */
        latch(c, number, 1);
    }
    put(&c->level, number, level);
}

uint32_t lp_scs_vtor(lp_native *n) { return scs(n)->vtor; }

/* ---- SysTick (B3.3) */

static int systick_running(const lp_scs *c) { return (c->st_csr & CSR_ENABLE) != 0; }

static uint64_t tick_ps(lp_native *n)
{
    uint64_t hz = n->s.hclk_hz != 0 ? n->s.hclk_hz : DEFAULT_HCLK_HZ;
    if (!(scs(n)->st_csr & CSR_CLKSOURCE)) {
        hz /= 8u;
    }
    if (hz == 0) { /* below 8 Hz: no model runs there; one tick a second rather than a division by 0 */
        hz = 1;
    }
    uint64_t ps = PS_PER_S / hz;
    return ps != 0 ? ps : 1u;
}

/* Whole ticks from the run's start to t, rounded down (negative before the start, as in Python). */
static int64_t ticks(lp_native *n, uint64_t t_ps)
{
    int64_t d = (int64_t)(t_ps - scs(n)->st_start_ps), tick = (int64_t)tick_ps(n);
    int64_t q = d / tick;
    return (d % tick != 0 && d < 0) ? q - 1 : q;
}

/* CVR after k ticks: counting down from the start value, then RVR..0 over and over. */
static uint32_t value_at(const lp_scs *c, int64_t k)
{
    int64_t s = c->st_start_value, r = c->st_reload;
    if (k <= s) {
        return (uint32_t)(s - k);
    }
    if (r == 0) {
        return 0;
    }
    return (uint32_t)(r - (k - s - 1) % (r + 1));
}

/* The tick of the run's first 1 -> 0 step, -1 when there is none (it starts at 0 and RVR is 0). */
static int64_t first_hit(const lp_scs *c)
{
    int64_t s = c->st_start_value, r = c->st_reload;
    if (s >= 1) {
        return s;
    }
    return r != 0 ? s + r + 1 : -1;
}

/* How many 1 -> 0 steps happened in ticks 1..k (each sets COUNTFLAG and pends SysTick). */
static uint64_t hits_until(const lp_scs *c, int64_t k)
{
    int64_t first = first_hit(c), r = c->st_reload;
    if (first < 0 || k < first) {
        return 0;
    }
    return 1u + (r != 0 ? (uint64_t)((k - first) / (r + 1)) : 0u);
}

static void systick_restart(lp_native *n, uint32_t value)
{
    lp_scs *c = scs(n);
    c->st_start_value = value;
    c->st_start_ps = lp_now(n);
    c->st_seen_hits = 0;
}

void lp_scs_advance(lp_native *n, uint64_t t_ps)
{
    lp_scs *c = scs(n);
    if (!systick_running(c)) {
        return;
    }
    uint64_t hits = hits_until(c, ticks(n, t_ps));
    if (hits > c->st_seen_hits) {
        c->st_seen_hits = hits;
        c->st_countflag = 1;
        if (c->st_csr & CSR_TICKINT) {
            latch(c, SYSTICK, 1);
        }
    }
}

/* The time of the next 1 -> 0 step that pends SysTick, LP_NEVER when none will. */
uint64_t lp_scs_next_event(lp_native *n)
{
    lp_scs *c = scs(n);
    if (!systick_running(c) || !(c->st_csr & CSR_TICKINT)) {
        return LP_NEVER;
    }
    int64_t first = first_hit(c);
    if (first < 0) {
        return LP_NEVER;
    }
    uint64_t r = c->st_reload, k;
    if (r != 0) {
        k = (uint64_t)first + c->st_seen_hits * (r + 1u);
    } else if (c->st_seen_hits == 0) { /* RVR 0: the counter stops at 0 after its one step */
        k = (uint64_t)first;
    } else {
        return LP_NEVER;
    }
    uint64_t tick = tick_ps(n);
    if (k > (LP_NEVER - 1u - c->st_start_ps) / tick) { /* past 2^64 ps: as good as never */
        return LP_NEVER;
    }
    return c->st_start_ps + k * tick;
}

/* ---- registers */

/* The priorities of 4 consecutive numbers from `first`, one a byte (IPR, SHPR). */
static uint32_t priority_word(const lp_scs *c, int first)
{
    uint32_t v = 0;
    for (int i = 0; i < 4 && first + i < LP_EXCEPTION_NUMBERS; i++) {
        v |= (uint32_t)c->priority[first + i] << (8 * i);
    }
    return v;
}

static uint32_t pending_word(const lp_scs *c, int first)
{
    uint32_t v = 0;
    for (int i = 0; i < 32 && first + i < LP_EXCEPTION_NUMBERS; i++) {
        v |= (uint32_t)is_pending(c, first + i) << i;
    }
    return v;
}

/* ICSR (B3.2.4): VECTACTIVE the lowest active number, VECTPENDING the highest pending one (SysTick
 * brought to now first, so PENDSTSET shows a count to 0 since the access began). */
static uint32_t icsr(lp_native *n)
{
    lp_scs *c = scs(n);
    int active = next_in(&c->active, 0);
    int pending = lp_nvic_highest_pending(n);
    uint32_t a = active < 0 ? 0u : (uint32_t)active, p = pending < 0 ? 0u : (uint32_t)pending;
    return (a & 0x1FFu) | ((p & 0x1FFu) << 12) | (p >= 16 ? ICSR_ISRPENDING : 0u) |
           ((uint32_t)has(&c->latched, PENDSV) << 28) | ((uint32_t)has(&c->latched, SYSTICK) << 26);
}

static uint32_t read_word(lp_native *n, uint32_t off)
{
    lp_scs *c = scs(n);
    if (off == 0x010) {
        uint32_t v = c->st_csr | (c->st_countflag << 16);
        c->st_countflag = 0; /* COUNTFLAG clears on read (B3.3.3) */
        return v;
    }
    if (off == 0x014) {
        return c->st_reload;
    }
    if (off == 0x018) { /* stopped: the value it would start from */
        return systick_running(c) ? value_at(c, ticks(n, lp_now(n))) : c->st_start_value;
    }
    if ((off >= 0x100 && off < 0x120) || (off >= 0x180 && off < 0x1A0)) { /* ISER, ICER */
        return field(&c->enabled, 16 + (int)(off & 0x1Fu) * 8);
    }
    if ((off >= 0x200 && off < 0x220) || (off >= 0x280 && off < 0x2A0)) { /* ISPR, ICPR */
        return pending_word(c, 16 + (int)(off & 0x1Fu) * 8);
    }
    if (off >= 0x300 && off < 0x320) { /* IABR */
        return field(&c->active, 16 + (int)(off - 0x300) * 8);
    }
    if (off >= 0x400 && off < 0x4F0) { /* IPR */
        return priority_word(c, 16 + (int)(off - 0x400));
    }
    if (off >= 0xD18 && off < 0xD24) { /* SHPR1..3 */
        return priority_word(c, 4 + (int)(off - 0xD18));
    }
    switch (off) {
    case 0xD00: return CPUID;
    case 0xD04: return icsr(n);
    case 0xD08: return c->vtor;
    case 0xD0C: return AIRCR_READ_KEY | (c->prigroup << 8);
    case 0xD10: return c->scr;
    case 0xD14: return c->ccr;
    case 0xD24: return c->shcsr;
    case 0xD88: return c->cpacr;
    case 0xF34: return c->fpccr;
    default: return 0; /* STK_CALIB 0x01C and everything not modelled */
    }
}

uint32_t lp_scs_read(lp_native *n, uint32_t offset, uint32_t size)
{
    return lp_lane(read_word(n, offset & ~3u), offset, size);
}

/* The word a narrow write merges into: the stored registers (CSR without COUNTFLAG, which a read
 * would clear), 0 for the write-only and the computed ones. */
static uint32_t peek(lp_native *n, uint32_t off)
{
    switch (off) {
    case 0x010: return scs(n)->st_csr;
    case 0x014: case 0xD08: case 0xD10: case 0xD14: case 0xD24: case 0xD88: case 0xF34: return read_word(n, off);
    default: return 0;
    }
}

/* IPR and SHPR take byte writes: each byte of the access is one number's priority. */
static int write_priorities(lp_scs *c, uint32_t offset, uint32_t size, uint32_t value)
{
    int first;
    if (offset >= 0x400 && offset < 0x4F0) {
        first = 16 + (int)(offset - 0x400);
    } else if (offset >= 0xD18 && offset < 0xD24) {
        first = 4 + (int)(offset - 0xD18);
    } else {
        return 0;
    }
    for (uint32_t i = 0; i < size && i < 4u; i++) {
        if (first + (int)i < LP_EXCEPTION_NUMBERS) {
            c->priority[first + (int)i] = (uint8_t)((value >> (8u * i)) & PRIORITY_MASK);
        }
    }
    return 1;
}

static void write_csr(lp_native *n, uint32_t word)
{
    lp_scs *c = scs(n);
    int was = systick_running(c);
    c->st_csr = word & (CSR_ENABLE | CSR_TICKINT | CSR_CLKSOURCE);
    if (systick_running(c) && !was) { /* a new run from the value it stopped at (its start value) */
        systick_restart(n, c->st_start_value);
    }
}

/* ICSR: set and clear SysTick's and PendSV's pending state (a clear wins over a set). */
static void write_icsr(lp_scs *c, uint32_t word)
{
    if (word & ICSR_PENDSTSET) {
        latch(c, SYSTICK, 1);
    }
    if (word & ICSR_PENDSTCLR) {
        latch(c, SYSTICK, 0);
    }
    if (word & ICSR_PENDSVSET) {
        latch(c, PENDSV, 1);
    }
    if (word & ICSR_PENDSVCLR) {
        latch(c, PENDSV, 0);
    }
}

static void write_aircr(lp_native *n, uint32_t word)
{
    if (word >> 16 != VECTKEY) { /* ignored without the key (B3.2.6) */
        return;
    }
    scs(n)->prigroup = (word >> 8) & 7u;
    if ((word & AIRCR_SYSRESETREQ) && n->s.system_reset != NULL) {
        n->s.system_reset();
    }
}

void lp_scs_write(lp_native *n, uint32_t offset, uint32_t size, uint32_t value)
{
    lp_scs *c = scs(n);
    if (write_priorities(c, offset, size, value)) {
        return;
    }
    uint32_t off = offset & ~3u, word = lp_merge_write(peek(n, off), offset, size, value);
    if (off == 0x010) {
        write_csr(n, word);
    } else if (off == 0x014) {
        c->st_reload = word & RVR_MASK;
    } else if (off == 0x018) { /* any write clears the counter and COUNTFLAG (B3.3.4) */
        c->st_countflag = 0;
        systick_restart(n, 0);
    } else if ((off >= 0x100 && off < 0x120) || (off >= 0x180 && off < 0x1A0)) { /* ISER, ICER */
        put_field(&c->enabled, 16 + (int)(off & 0x1Fu) * 8, word, off < 0x180);
    } else if ((off >= 0x200 && off < 0x220) || (off >= 0x280 && off < 0x2A0)) { /* ISPR, ICPR */
        put_field(&c->latched, 16 + (int)(off & 0x1Fu) * 8, word, off < 0x280);
    } else if (off == 0xD04) {
        write_icsr(c, word);
    } else if (off == 0xD08) {
        c->vtor = word & VTOR_MASK;
    } else if (off == 0xD0C) {
        write_aircr(n, word);
    } else if (off == 0xD10) {
        c->scr = word;
    } else if (off == 0xD14) {
        c->ccr = word;
    } else if (off == 0xD24) {
        c->shcsr = word;
    } else if (off == 0xD88) {
        c->cpacr = word;
    } else if (off == 0xF34) {
        c->fpccr = word;
    } else if (off == 0xF00 && (word & 0x1FFu) < LP_IRQ_LINES) { /* STIR: pends IRQ INTID */
        latch(c, 16 + (int)(word & 0x1FFu), 1);
    }
}

void lp_scs_reset(lp_native *n)
{
    lp_scs *c = scs(n);
    *c = (lp_scs){0};
    c->ccr = CCR_RESET;
    c->fpccr = FPCCR_RESET;
}
