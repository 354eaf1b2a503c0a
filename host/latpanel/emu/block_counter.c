/* The machine's instruction counter, as a Unicorn block hook in C: Unicorn calls it at the start of
 * every translated block it runs, a Python hook there would cost a microsecond each time. It adds
 * the block's instruction count (Thumb-2: a halfword whose top five bits are 0b11101, 0b11110 or
 * 0b11111 starts a 32-bit instruction, ARMv7-M A5.1) and stops the run once the count has reached
 * the limit the machine set (the next event). A stop from this hook keeps the block from running
 * (Unicorn checks the stop request before the block's code), so a block is counted only when it
 * is let run: the count is exact, and a block longer than the time left still runs (the slice ends
 * up to one block late) instead of being refused forever. latpanel/emu/machine.py reads and sets
 * the fields through ctypes. */
#include <stdint.h>

typedef struct {
    uint64_t instructions;    /* counted so far */
    uint64_t limit;           /* stop the run once instructions >= limit */
    const uint8_t *flash;     /* the flash buffer, mapped at 0 and at 0x08000000 */
    uint64_t flash_size;
    const uint8_t *sram;      /* SRAM, mapped at 0x20000000 */
    uint64_t sram_size;
    int (*emu_stop)(void *uc);
    uint64_t blocks;
} lp_block_counter;

static uint64_t count(const uint8_t *p, uint32_t size)
{
    uint64_t n = 0;
    for (uint32_t i = 0; i + 1u < size; n++) {
        i += ((p[i + 1u] >> 3) >= 0x1Du) ? 4u : 2u;
    }
    return n;
}

void lp_block_hook(void *uc, uint64_t address, uint32_t size, void *user)
{
    lp_block_counter *c = user;
    if (c->instructions >= c->limit) {
        c->emu_stop(uc);
        return;
    }
    uint64_t n;
    if (address >= 0x08000000u && address - 0x08000000u + size <= c->flash_size) {
        n = count(c->flash + (address - 0x08000000u), size);
    } else if (address + size <= c->flash_size) {
        n = count(c->flash + address, size);
    } else if (address >= 0x20000000u && address - 0x20000000u + size <= c->sram_size) {
        n = count(c->sram + (address - 0x20000000u), size);
    } else {
        n = (size + 2u) / 3u; /* nowhere the machine maps code: an estimate */
    }
    c->instructions += n;
    c->blocks++;
    /* A branch to itself (B . = 0xE7FE) is a dead loop: nothing changes until an interrupt or a
     * reset, so its time passes at once, up to the next event, counted as the instructions it
     * would have run. */
    if (size == 2u && c->flash_size && address >= 0x08000000u && address - 0x08000000u + 2u <= c->flash_size) {
        const uint8_t *p = c->flash + (address - 0x08000000u);
        if (p[0] == 0xFEu && p[1] == 0xE7u && c->instructions < c->limit) {
            c->instructions = c->limit;
        }
    }
}
