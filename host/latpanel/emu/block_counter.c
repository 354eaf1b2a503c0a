/* The machine's clock: a Unicorn block hook in C that adds, at the start of every translated block
 * Unicorn runs, the block's instructions and its estimated Cortex-M4 cycles (a Python hook there
 * would cost a microsecond each time), and stops the run once the cycles have reached the limit
 * the machine set (the next event). latpanel/emu/machine.py reads and sets the fields through
 * ctypes; latpanel/emu/profile.py reads the per-exception counters and the function probes.
 *
 * Cycles per instruction: the Cortex-M4 Technical Reference Manual (ARM DDI 0439, r0p1; 100166_0001
 * 3.3.1 "Table of processor instructions", Table 3-1 "Processor instruction set summary", cycle
 * counts "based on a system with zero wait states": developer.arm.com/documentation/ddi0439, and
 * infocenter.arm.com/help/topic/com.arm.doc.100166_0001_00_en/ric1417175924567.html), by
 * instruction class decoded from the Thumb-2 encodings (ARMv7-M Architecture Reference Manual A5.2
 * 16-bit, A5.3 32-bit):
 *   data processing, MOV/MOVW/MOVT, shifts, compare, logic, bit field, extend, reverse, saturate,
 *     SIMD, CLZ, IT, NOP and hints, MUL, MLA, MLS, the DSP multiplies      1
 *   SMULL, UMULL, SMLAL, UMLAL (Cortex-M4: single cycle; the M3's 3-7 do not apply)   1
 *   SDIV, UDIV: "2 to 12", early termination on the operands, which a block's cost cannot see:
 *     the table's upper figure                                                           12
 *   LDR/STR (all sizes, immediate, register, literal, exclusive)                         2
 *     "neighbouring load and store single instructions can pipeline their address and data
 *     phases": one that follows another costs 1, unless its address uses the register the
 *     previous load wrote ("Load/store timings", TRM 3.3.2, as in the Cortex-M3 TRM DDI 0337I:
 *     "if ... the destination of the first LDR is not used to compute the address for the next
 *     instruction, then one cycle is removed from the cost of the next instruction")
 *   LDRD, STRD 1 + N = 3; LDM, STM, PUSH, POP 1 + N (N registers, PC and LR included)
 *   branches B, B<c>, CBZ, BL, BX, BLX, TBB/TBH (2), LDR PC (2), POP/LDM with PC, MOV/ADD PC: the
 *     table's figure without P, plus P when the branch is taken (below)
 *   MRS, MSR, CPSIE, CPSID "1 or 2": 2; DMB, DSB 1 + B with B's minimum 0: 1; ISB 1 + P: 3
 *   conditional instructions in an IT block count as executed whether they pass or not
 * P, the pipeline refill, is "1 to 3 depending on the alignment and width of the target
 * instruction, and whether the processor manages to speculate the address early": taken as 2. A
 * branch is taken when the next block does not start where the last one ended (a block ends at
 * every branch); the machine moving the PC itself (exception entry and return, whose 12 and 10
 * cycles include the refill) is no branch.
 *
 * Flash wait states and the ART accelerator (RM0090 3.4, 3.5): FLASH_ACR.LATENCY wait states per
 * flash read, 5 at 168 MHz (firmware/ports/stm32f4/clock.c sets ACR = 5 | PRFTEN | ICEN | DCEN).
 * The instruction cache is 64 lines of 128 bits (RM0090 3.5.2); RM0090 does not say how it is
 * organised: modelled fully associative with least-recently-used replacement (as the H7's ART is,
 * RM0399 6.2). A fetch that is not sequential (a taken branch, an exception's first instruction)
 * from a 128-bit line not in the cache costs LATENCY cycles; sequential lines come from the prefetch
 * buffer at no cost (with PRFTEN; without it each new line costs LATENCY too; the line the last
 * block ended in is no new line); with ICEN clear every line misses. Data reads from flash (literal
 * pools, constant tables) are assumed to hit the data cache (DCEN): no wait states. SRAM and CCM
 * have none (RM0090 2.3.1). Not modelled: bus contention with DMA, the write buffer, unaligned
 * accesses, the 32-bit-instruction streams the prefetch cannot keep up with at 5 wait states.
 *
 * Each block's instruction count and cycles are decoded once and kept in a table by (address, size)
 * (a generation number, bumped when the flash changes, retires the old entries). A stop from this
 * hook keeps the block from running (Unicorn checks the stop request before the block's code), so
 * a block is counted only when it is let run, and a block longer than the time left still runs (the
 * slice ends up to one block late) instead of being refused forever. When the machine stops a run in
 * the middle of a block (a hook after CPSIE), the part not run is a credit taken off the block that
 * resumes there: every instruction is counted once. */
#include <stdint.h>
#include <string.h>

#define LP_P 2u                /* pipeline refill, cycles */
#define LP_DIV 12u             /* SDIV, UDIV */
#define LP_SPECIAL 2u          /* MRS, MSR, CPS */
#define LP_EXCEPTIONS 128u     /* counters per exception number (0: thread mode) */
#define LP_PROBES 4u
#define LP_PROBE_DEPTH 8u
#define LP_NO_ADDRESS UINT64_MAX
#define LP_ART_LINES 64u
#define LP_CACHE_ENTRIES 16384u /* decode table, a power of two */

#define FLAG_ICEN 1u
#define FLAG_PRFTEN 2u

typedef struct {
    uint32_t address, size, generation, instructions, cycles, unused;
} lp_decoded;

typedef struct {
    uint64_t ret, sp;          /* where the call returns, and SP at entry (again at the return) */
    uint64_t exception;        /* the context it runs in */
    uint64_t instructions, cycles; /* that context's counters at entry */
} lp_open_call;

typedef struct {
    uint64_t entry;            /* the function's first instruction, 0: probe unused */
    uint64_t depth;            /* calls in progress */
    uint64_t missed;           /* calls deeper than LP_PROBE_DEPTH, not measured */
    uint64_t calls, instructions, cycles, last_instructions, last_cycles, max_cycles;
    lp_open_call open[LP_PROBE_DEPTH];
} lp_probe;

typedef struct {
    uint64_t instructions;     /* counted so far */
    uint64_t cycles;           /* estimated core cycles so far */
    uint64_t limit;            /* stop the run once cycles >= limit */
    const uint8_t *flash;      /* the flash buffer, mapped at 0 and at 0x08000000 */
    uint64_t flash_size;
    const uint8_t *sram;       /* SRAM, mapped at 0x20000000 */
    uint64_t sram_size;
    int (*emu_stop)(void *uc);
    int (*reg_read)(void *uc, int regid, void *value);
    void *uc;                  /* the engine, for the PC when a run has ended */
    int64_t sp_reg, lr_reg, pc_reg; /* Unicorn's register ids */
    uint64_t blocks;
    uint64_t exception;        /* the active exception (0: thread mode), set by the machine */
    uint64_t wait_states;      /* FLASH_ACR.LATENCY */
    uint64_t flash_flags;      /* FLAG_ICEN | FLAG_PRFTEN as FLASH_ACR has them */
    uint64_t expect;           /* where the last block ended; LP_NO_ADDRESS after the machine moved the PC */
    uint64_t block_address, block_size; /* the last block counted */
    uint64_t stopped;          /* the last hook call stopped the run (its block did not run) */
    uint64_t credit_address, credit_exception, credit_instructions, credit_cycles;
    uint64_t generation;       /* of the decode table: bumped when code changes */
    lp_decoded *decoded;       /* LP_CACHE_ENTRIES entries (owned by the machine), or NULL: decode every time */
    uint64_t art_used;
    uint64_t art_recent;       /* (first << 32) | last line of the last fetch: the most recent lines */
    uint32_t art[LP_ART_LINES]; /* flash line numbers, most recently used first */
    uint64_t exception_instructions[LP_EXCEPTIONS];
    uint64_t exception_cycles[LP_EXCEPTIONS];
    lp_probe probes[LP_PROBES];
} lp_block_counter;

uint64_t lp_decode_table_bytes(void) { return (uint64_t)LP_CACHE_ENTRIES * sizeof(lp_decoded); }
uint64_t lp_counter_bytes(void) { return sizeof(lp_block_counter); }

/* ---- the decoder ---- */

enum { LS_NONE = 0, LS_LOAD = 1, LS_STORE = 2 };

typedef struct {
    unsigned length;   /* 2 or 4 bytes */
    unsigned cycles;   /* as the table gives it, loads and stores at their unpipelined 2 */
    unsigned ls;       /* a single load or store (LS_LOAD / LS_STORE) */
    int rt, rn, rm;    /* its data and address registers (-1: none) */
} lp_insn;

static unsigned popcount16(unsigned v)
{
    unsigned n = 0;
    for (v &= 0xFFFFu; v; v &= v - 1u) {
        n++;
    }
    return n;
}

static void single(lp_insn *d, unsigned ls, int rt, int rn, int rm)
{
    d->cycles = 2u;
    d->ls = ls;
    d->rt = rt;
    d->rn = rn;
    d->rm = rm;
}

/* A5.2: 16-bit encodings */
static void decode16(unsigned hw, lp_insn *d)
{
    const unsigned op = hw >> 10;
    const int lo0 = (int)(hw & 7u), lo3 = (int)((hw >> 3) & 7u), lo6 = (int)((hw >> 6) & 7u);
    const int hi8 = (int)((hw >> 8) & 7u);
    if (op == 0x12u || op == 0x13u) { /* LDR (literal) */
        single(d, LS_LOAD, hi8, 15, -1);
    } else if (op >= 0x14u && op <= 0x17u) { /* register offset: STR STRH STRB LDRSB LDR LDRH LDRB LDRSH */
        single(d, ((hw >> 9) & 7u) >= 3u ? LS_LOAD : LS_STORE, lo0, lo3, lo6);
    } else if (op >= 0x18u && op <= 0x23u) { /* word/byte and halfword, immediate offset */
        single(d, (hw & 0x0800u) ? LS_LOAD : LS_STORE, lo0, lo3, -1);
    } else if (op >= 0x24u && op <= 0x27u) { /* SP-relative */
        single(d, (hw & 0x0800u) ? LS_LOAD : LS_STORE, hi8, 13, -1);
    } else if ((hw & 0xFE00u) == 0xB400u || (hw & 0xFE00u) == 0xBC00u) { /* PUSH (LR in bit 8), POP (PC in bit 8) */
        d->cycles = 1u + popcount16(hw & 0x1FFu);
    } else if ((hw & 0xFFE8u) == 0xB660u) { /* CPSIE, CPSID */
        d->cycles = LP_SPECIAL;
    } else if (op == 0x30u || op == 0x31u || op == 0x32u || op == 0x33u) { /* STM, LDM */
        d->cycles = 1u + popcount16(hw & 0xFFu);
    }
    /* everything else: data processing, ADR, ADD SP, CBZ, IT, hints, B, B<c>, BX, BLX: 1 */
}

/* A5.3.6: load/store dual or exclusive, table branch */
static void decode_dual(unsigned hw1, unsigned hw2, lp_insn *d)
{
    const unsigned a = (hw1 >> 7) & 3u, b = (hw1 >> 4) & 3u, op3 = (hw2 >> 4) & 0xFu;
    const int rn = (int)(hw1 & 0xFu), rt = (int)(hw2 >> 12);
    if (a == 0u && b == 0u) {
        single(d, LS_STORE, rt, rn, -1); /* STREX */
    } else if (a == 0u && b == 1u) {
        single(d, LS_LOAD, rt, rn, -1); /* LDREX */
    } else if (a == 1u && b == 0u) {
        single(d, LS_STORE, rt, rn, -1); /* STREXB, STREXH */
    } else if (a == 1u && b == 1u) {
        if (op3 <= 1u) {
            d->cycles = 2u; /* TBB, TBH: 2 + P */
        } else if (op3 == 4u || op3 == 5u) {
            single(d, LS_LOAD, rt, rn, -1); /* LDREXB, LDREXH */
        }
    } else {
        d->cycles = 3u; /* LDRD, STRD: 1 + N, N = 2 */
    }
}

/* A5.3: 32-bit encodings */
static void decode32(unsigned hw1, unsigned hw2, lp_insn *d)
{
    const unsigned op1 = (hw1 >> 11) & 3u, op2 = (hw1 >> 4) & 0x7Fu;
    const int rn = (int)(hw1 & 0xFu), rt = (int)(hw2 >> 12);
    if (op1 == 1u) {
        if ((op2 & 0x64u) == 0x00u) {
            d->cycles = 1u + popcount16(hw2); /* LDM, STM, PUSH.W, POP.W */
        } else if ((op2 & 0x64u) == 0x04u) {
            decode_dual(hw1, hw2, d);
        }
        /* data processing (shifted register), coprocessor: 1 */
    } else if (op1 == 2u) {
        if (hw2 & 0x8000u) { /* A5.3.4 branches and miscellaneous control */
            const unsigned o = op2;
            if ((hw2 & 0x5000u) == 0u && (o & 0x38u) == 0x38u) {
                if (o == 0x38u || o == 0x39u || o == 0x3Eu || o == 0x3Fu) {
                    d->cycles = LP_SPECIAL; /* MSR, MRS */
                } else if (o == 0x3Bu && ((hw2 >> 4) & 0xFu) == 6u) {
                    d->cycles = 1u + LP_P; /* ISB */
                }
            }
        }
        /* data processing (immediate), B.W, B<c>.W, BL, hints, DMB, DSB, CLREX: 1 */
    } else if (op1 == 3u) {
        if ((op2 & 0x71u) == 0x00u) { /* A5.3.10 store single */
            const int reg = !(hw1 & 0x80u) && ((hw2 >> 6) & 0x3Fu) == 0u;
            single(d, LS_STORE, rt, rn, reg ? (int)(hw2 & 0xFu) : -1);
        } else if ((op2 & 0x67u) == 0x01u || (op2 & 0x67u) == 0x03u || (op2 & 0x67u) == 0x05u) {
            /* A5.3.7-9 load byte (and PLD/PLI hints), halfword, word; LDR PC is 2 + P */
            const int reg = rn != 15 && !(hw1 & 0x80u) && ((hw2 >> 6) & 0x3Fu) == 0u;
            single(d, LS_LOAD, rt, rn, reg ? (int)(hw2 & 0xFu) : -1);
        } else if ((op2 & 0x78u) == 0x38u) { /* A5.3.14 long multiply, divide */
            const unsigned o = (hw1 >> 4) & 7u;
            if (o == 1u || o == 3u) {
                d->cycles = LP_DIV;
            }
        }
        /* data processing (register), multiply and accumulate, long multiply, coprocessor: 1 */
    }
}

/* The instruction at p (avail bytes left); 32-bit when the top five bits of the first halfword
 * are 0b11101, 0b11110 or 0b11111 (A5.1). */
static void decode(const uint8_t *p, uint32_t avail, lp_insn *d)
{
    const unsigned hw1 = (unsigned)p[0] | ((unsigned)p[1] << 8);
    d->cycles = 1u;
    d->ls = LS_NONE;
    d->rt = d->rn = d->rm = -1;
    if ((hw1 >> 11) >= 0x1Du) {
        d->length = 4u;
        if (avail >= 4u) {
            decode32(hw1, (unsigned)p[2] | ((unsigned)p[3] << 8), d);
        }
    } else {
        d->length = 2u;
        decode16(hw1, d);
    }
}

/* One single load/store right after another pipelines (costs 1) unless its address needs the
 * register the previous load wrote. */
static unsigned cost(const lp_insn *d, const lp_insn *prev)
{
    if (d->ls != LS_NONE && prev->ls != LS_NONE) {
        const int dependent = prev->ls == LS_LOAD && (prev->rt == d->rn || prev->rt == d->rm);
        if (!dependent) {
            return 1u;
        }
    }
    return d->cycles;
}

/* Instructions and cycles of the code p[0, size), and of the part from `from` on. */
static void measure(const uint8_t *p, uint32_t size, uint32_t from, uint64_t *n, uint64_t *cycles,
                    uint64_t *tail_n, uint64_t *tail_cycles)
{
    lp_insn prev = {2u, 1u, LS_NONE, -1, -1, -1}, d;
    *n = *cycles = *tail_n = *tail_cycles = 0;
    for (uint32_t i = 0; i + 1u < size; i += d.length) {
        decode(p + i, size - i, &d);
        const unsigned c = cost(&d, &prev);
        *n += 1u;
        *cycles += c;
        if (i >= from) {
            *tail_n += 1u;
            *tail_cycles += c;
        }
        prev = d;
    }
}

/* ---- where the code is ---- */

static const uint8_t *code_at(const lp_block_counter *c, uint64_t address, uint32_t size, int64_t *flash_offset)
{
    *flash_offset = -1;
    if (address >= 0x08000000u && address - 0x08000000u + size <= c->flash_size) {
        *flash_offset = (int64_t)(address - 0x08000000u);
    } else if (address + size <= c->flash_size) {
        *flash_offset = (int64_t)address;
    } else if (address >= 0x20000000u && address - 0x20000000u + size <= c->sram_size) {
        return c->sram + (address - 0x20000000u);
    } else {
        return NULL;
    }
    return c->flash + *flash_offset;
}

/* ---- the ART instruction cache ---- */

static int art_hit(lp_block_counter *c, uint32_t line)
{
    uint64_t n = c->art_used;
    if (n > 0u && c->art[0] == line) {
        return 1; /* the most recent line again: nothing moves */
    }
    for (uint64_t i = 1; i < n; i++) {
        if (c->art[i] == line) {
            memmove(&c->art[1], &c->art[0], i * sizeof c->art[0]);
            c->art[0] = line;
            return 1;
        }
    }
    if (n < LP_ART_LINES) {
        c->art_used = ++n;
    }
    memmove(&c->art[1], &c->art[0], (n - 1u) * sizeof c->art[0]);
    c->art[0] = line;
    return 0;
}

static inline uint64_t fetch_wait(lp_block_counter *c, uint64_t offset, uint32_t size, int sequential)
{
    if (c->wait_states == 0u || size == 0u) {
        return 0;
    }
    uint64_t wait = 0;
    const uint32_t first = (uint32_t)(offset >> 4), last = (uint32_t)((offset + size - 1u) >> 4);
    /* the line the last block ended in is being executed: no fetch */
    const uint32_t from = sequential && offset > 0u && ((offset - 1u) >> 4) == first ? first + 1u : first;
    const int cached = (c->flash_flags & FLAG_ICEN) != 0u;
    const uint64_t span = ((uint64_t)from << 32) | last;
    if (from > last || (cached && span == c->art_recent)) {
        return 0; /* the lines the last fetch left most recent, in the same order: hits, no change */
    }
    for (uint32_t line = from; line <= last; line++) {
        const int hit = cached ? art_hit(c, line) : 0;
        const int seq = sequential || line != first;
        if (!hit && (!seq || !(c->flash_flags & FLAG_PRFTEN))) {
            wait += c->wait_states;
        }
    }
    c->art_recent = cached && last - from < LP_ART_LINES ? span : LP_NO_ADDRESS;
    return wait;
}

/* ---- the hook ---- */

static void costs(lp_block_counter *c, const uint8_t *code, uint64_t address, uint32_t size, int cacheable,
                  uint64_t *n, uint64_t *cycles)
{
    uint64_t tn, tc;
    if (code == NULL) {
        *n = (size + 2u) / 3u; /* nowhere the machine maps code: an estimate */
        *cycles = *n;
        return;
    }
    if (!cacheable || c->decoded == NULL) {
        measure(code, size, size, n, cycles, &tn, &tc);
        return;
    }
    const uint32_t key = (uint32_t)address;
    lp_decoded *e = &c->decoded[((key >> 1) ^ (key >> 13) ^ (size << 5)) & (LP_CACHE_ENTRIES - 1u)];
    if (e->address != key || e->size != size || e->generation != (uint32_t)c->generation) {
        measure(code, size, size, n, cycles, &tn, &tc);
        e->address = key;
        e->size = size;
        e->generation = (uint32_t)c->generation;
        e->instructions = (uint32_t)*n;
        e->cycles = (uint32_t)*cycles;
    }
    *n = e->instructions;
    *cycles = e->cycles;
}

static void add(lp_block_counter *c, uint64_t n, uint64_t cycles)
{
    const uint64_t x = c->exception < LP_EXCEPTIONS ? c->exception : LP_EXCEPTIONS - 1u;
    c->instructions += n;
    c->cycles += cycles;
    c->exception_instructions[x] += n;
    c->exception_cycles[x] += cycles;
}

static uint64_t reg(lp_block_counter *c, void *uc, int64_t id)
{
    uint32_t v = 0;
    c->reg_read(uc, (int)id, &v);
    return v;
}

/* A block starting at a probed function's entry opens a call; one starting at an open call's
 * return address, in its context, with SP back where it was, closes it. */
static void probe_block(lp_block_counter *c, void *uc, uint64_t address)
{
    const uint64_t x = c->exception < LP_EXCEPTIONS ? c->exception : LP_EXCEPTIONS - 1u;
    for (unsigned k = 0; k < LP_PROBES; k++) {
        lp_probe *p = &c->probes[k];
        if (p->entry == 0u) {
            continue;
        }
        if (p->depth > 0u) {
            lp_open_call *o = &p->open[p->depth - 1u];
            if (address == o->ret && o->exception == x && reg(c, uc, c->sp_reg) == o->sp) {
                const uint64_t n = c->exception_instructions[x] - o->instructions;
                const uint64_t cy = c->exception_cycles[x] - o->cycles;
                p->depth--;
                p->calls++;
                p->instructions += n;
                p->cycles += cy;
                p->last_instructions = n;
                p->last_cycles = cy;
                if (cy > p->max_cycles) {
                    p->max_cycles = cy;
                }
            }
        }
        if (address == p->entry) {
            if (p->depth >= LP_PROBE_DEPTH) {
                p->missed++;
                continue;
            }
            lp_open_call *o = &p->open[p->depth++];
            o->ret = reg(c, uc, c->lr_reg) & ~1ull;
            o->sp = reg(c, uc, c->sp_reg);
            o->exception = x;
            o->instructions = c->exception_instructions[x];
            o->cycles = c->exception_cycles[x];
        }
    }
}

void lp_block_hook(void *uc, uint64_t address, uint32_t size, void *user)
{
    lp_block_counter *c = user;
    if (c->cycles >= c->limit) {
        c->stopped = 1;
        c->emu_stop(uc);
        return;
    }
    c->stopped = 0;
    const int sequential = address == c->expect;
    if (!sequential && c->expect != LP_NO_ADDRESS) {
        add(c, 0, LP_P); /* the last block's branch was taken */
    }
    /* the rest of a block counted before the machine stopped it here: counted (and probed) once */
    const int resumed = c->credit_address == address && c->credit_exception == c->exception;
    if (c->probes[0].entry != 0u && !resumed) {
        probe_block(c, uc, address);
    }
    int64_t flash_offset;
    const uint8_t *code = code_at(c, address, size, &flash_offset);
    uint64_t n, cycles;
    costs(c, code, address, size, flash_offset >= 0, &n, &cycles);
    if (flash_offset >= 0) {
        cycles += fetch_wait(c, (uint64_t)flash_offset, size, sequential);
    }
    if (resumed) {
        n -= c->credit_instructions < n ? c->credit_instructions : n;
        cycles -= c->credit_cycles < cycles ? c->credit_cycles : cycles;
        c->credit_address = LP_NO_ADDRESS;
    }
    add(c, n, cycles);
    c->blocks++;
    c->expect = address + size;
    c->block_address = address;
    c->block_size = size;
    /* A branch to itself (B . = 0xE7FE) is a dead loop: nothing changes until an interrupt or a
     * reset, so its time passes at once, up to the next event, counted as the passes it would have
     * made (1 + P cycles each). */
    if (size == 2u && code != NULL && flash_offset >= 0 && code[0] == 0xFEu && code[1] == 0xE7u &&
        c->cycles < c->limit) {
        const uint64_t skipped = c->limit - c->cycles;
        add(c, (skipped + LP_P) / (1u + LP_P), skipped);
    }
}

/* A run has ended at the PC. If that is inside the last block counted (its first instruction
 * included) and the block was let run, a hook of the machine stopped it there: the rest of it, not
 * run, becomes a credit for the block that resumes at the PC, which is then sequential. */
void lp_counter_run_ended(lp_block_counter *c)
{
    if (c->stopped || c->block_size == 0u) {
        return;
    }
    const uint64_t pc = reg(c, c->uc, c->pc_reg) & ~1ull;
    if (pc < c->block_address || pc >= c->block_address + c->block_size) {
        return;
    }
    int64_t flash_offset;
    const uint8_t *code = code_at(c, c->block_address, (uint32_t)c->block_size, &flash_offset);
    if (code == NULL) {
        return;
    }
    uint64_t n, cycles, tail_n, tail_cycles;
    measure(code, (uint32_t)c->block_size, (uint32_t)(pc - c->block_address), &n, &cycles, &tail_n, &tail_cycles);
    c->credit_address = pc;
    c->credit_exception = c->exception;
    c->credit_instructions = tail_n;
    c->credit_cycles = tail_cycles;
    c->expect = pc;
    c->block_size = 0;
}

/* The machine moved the PC itself (exception entry or return, reset): no branch to charge. */
void lp_counter_jumped(lp_block_counter *c)
{
    c->expect = LP_NO_ADDRESS;
    c->block_size = 0;
}

/* The machine (native_cpu.c) moved the PC to an exception's handler, or back to the context now active. */
void lp_counter_enter(lp_block_counter *c, uint64_t exception)
{
    c->exception = exception;
    lp_counter_jumped(c);
}

/* Cycles the machine spends itself (exception entry and return), charged to `exception`. */
void lp_counter_charge(lp_block_counter *c, uint64_t cycles, uint64_t exception)
{
    const uint64_t x = exception < LP_EXCEPTIONS ? exception : LP_EXCEPTIONS - 1u;
    c->cycles += cycles;
    c->exception_cycles[x] += cycles;
}

/* A reset: thread mode, no call open, no credit; the counts go on. */
void lp_counter_reset(lp_block_counter *c)
{
    c->exception = 0;
    c->expect = LP_NO_ADDRESS;
    c->block_size = 0;
    c->credit_address = LP_NO_ADDRESS;
    for (unsigned k = 0; k < LP_PROBES; k++) {
        c->probes[k].depth = 0;
    }
}

/* Code changed: every decoded block is stale, and so is the ART cache. */
void lp_counter_code_changed(lp_block_counter *c)
{
    c->generation++;
    c->art_used = 0;
    c->art_recent = LP_NO_ADDRESS;
}

/* Instructions and cycles of the code at address (size bytes), as a block there would be counted
 * without wait states or branch penalty: for tests and the profile's reports. */
uint64_t lp_counter_measure(lp_block_counter *c, uint64_t address, uint32_t size, uint64_t *n)
{
    int64_t flash_offset;
    const uint8_t *code = code_at(c, address, size, &flash_offset);
    uint64_t cycles = 0, tn, tc;
    *n = 0;
    if (code != NULL) {
        measure(code, size, size, n, &cycles, &tn, &tc);
    }
    return cycles;
}
