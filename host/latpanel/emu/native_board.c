/* The pin board (latpanel/emu/board.py describes the electronics and the refresh): the drive pins'
 * trace decoded into light, in C because the board sees every pin change and every transfer of the
 * scan (in Python it took 40 % of the emulator's time while streaming). The caller (board.py) owns
 * every array and gives their sizes; the board keeps pointers only. Events come in time order; one
 * that comes late is taken at the latest time seen and counted. At the end of a complete refresh
 * the caller's refresh_end(t) reads lit/full (the perceived light is computed there, with numpy)
 * before the next refresh clears them. */
#include <stddef.h>
#include <string.h>

#include "native.h"

#define PENDING 8u /* transfers not yet clocked in (one, unless transfers overlap) */

enum { ROLE_NONE, ROLE_SCK, ROLE_MOSI, ROLE_LAT, ROLE_OE, ROLE_ADDRESS };
enum { C_REFRESHES, C_INCOMPLETE, C_PULSES, C_LATCHES, C_LIT_PS, C_LATCH_WHILE_LIT, C_ADDRESS_WHILE_LIT,
       C_UNKNOWN_ADDRESS, C_LATE, C_LAST_REFRESH_PS, C_NOW_PS, C_COUNTS };

typedef struct {
    uint64_t t0, per_bit, offset, nbits, done;
} lp_transfer;

typedef struct {
    uint8_t role[3][16]; /* port A..C, pin: ROLE_*, ROLE_ADDRESS + k for address bit k */
    uint32_t lat_active, oe_active;
    uint32_t rows, row_bits, addresses;
    const int32_t *row_of_address; /* addresses entries: row, or -1 */
    uint8_t *shift;                /* row_bits, a ring: chain index i is shift[(head + i) % row_bits] */
    uint32_t head;
    uint8_t *latched;              /* row_bits, by chain index */
    int64_t *lit;                  /* rows x row_bits, lit picoseconds of the refresh in progress */
    int64_t *full;                 /* rows: display time */
    uint8_t *seen;                 /* rows */
    uint8_t *pending_bits;
    uint64_t pending_capacity, pending_used;
    lp_transfer pending[PENDING];
    uint32_t pending_count;
    uint32_t sck, mosi, lat, oe_level;
    uint32_t address_levels, address_pending, address;
    int32_t row;
    uint64_t visit_start, display_from;
    uint32_t has_display_from, in_refresh;
    uint64_t refresh_start;
    uint64_t counts[C_COUNTS];
    void (*refresh_end)(uint64_t t_ps);
} lp_board;

uint64_t lp_board_bytes(void) { return sizeof(lp_board); }

void lp_board_init(lp_board *b, uint32_t rows, uint32_t row_bits, uint32_t addresses, const int32_t *row_of_address,
                   uint8_t *shift, uint8_t *latched, int64_t *lit, int64_t *full, uint8_t *seen, uint8_t *pending_bits,
                   uint64_t pending_capacity, uint32_t lat_active, uint32_t oe_active, void *refresh_end)
{
    memset(b, 0, sizeof *b);
    b->rows = rows;
    b->row_bits = row_bits;
    b->addresses = addresses;
    b->row_of_address = row_of_address;
    b->shift = shift;
    b->latched = latched;
    b->lit = lit;
    b->full = full;
    b->seen = seen;
    b->pending_bits = pending_bits;
    b->pending_capacity = pending_capacity;
    b->lat_active = lat_active;
    b->oe_active = oe_active;
    b->lat = 1u - lat_active; /* power-on: all pins low except OE, inactive */
    b->oe_level = 1u - oe_active;
    b->row = addresses ? row_of_address[0] : -1;
    memcpy(&b->refresh_end, &refresh_end, sizeof refresh_end);
}

void lp_board_role(lp_board *b, int port, int pin, int role) { b->role[port][pin] = (uint8_t)role; }

void lp_board_counts(const lp_board *b, uint64_t *out) { memcpy(out, b->counts, sizeof b->counts); }

static int oe_on(const lp_board *b) { return b->oe_level == b->oe_active; }

/* The bits enter at chain index 0 one after the other: the last one in ends nearest the input. */
static void push(lp_board *b, const uint8_t *bits, uint64_t count)
{
    uint32_t n = b->row_bits;
    if (n == 0) {
        return;
    }
    if (count > n) { /* the earlier ones are pushed off the far end */
        bits += count - n;
        count = n;
    }
    for (uint64_t k = 0; k < count; k++) {
        b->head = b->head ? b->head - 1u : n - 1u;
        b->shift[b->head] = bits[k];
    }
}

/* Moves into the shift register every pending bit whose SCK edge is at or before t. */
static void clock_in(lp_board *b, uint64_t t)
{
    while (b->pending_count) {
        lp_transfer *e = &b->pending[0];
        uint64_t edges = t < e->t0 ? 0u : (t - e->t0) / e->per_bit; /* edges after the first */
        uint64_t due = t < e->t0 ? 0u : (edges >= e->nbits ? e->nbits : edges + 1u);
        if (due > e->done) {
            push(b, b->pending_bits + e->offset + e->done, due - e->done);
            e->done = due;
        }
        if (e->done < e->nbits) {
            return;
        }
        memmove(&b->pending[0], &b->pending[1], (b->pending_count - 1u) * sizeof b->pending[0]);
        b->pending_count--;
    }
    b->pending_used = 0;
}

static void end_refresh(lp_board *b, uint64_t t)
{
    for (uint32_t r = 0; r < b->rows; r++) {
        if (!b->seen[r] || b->full[r] <= 0) {
            b->counts[C_INCOMPLETE]++;
            return;
        }
    }
    b->counts[C_REFRESHES]++;
    b->counts[C_LAST_REFRESH_PS] = t - b->refresh_start;
    if (b->refresh_end != NULL) {
        b->refresh_end(t);
    }
}

static void commit_address(lp_board *b, uint64_t t)
{
    b->address_pending = 0;
    uint32_t address = b->address_levels;
    if (address == b->address) {
        return;
    }
    b->address = address;
    if (oe_on(b)) {
        b->counts[C_ADDRESS_WHILE_LIT]++; /* the old row's data ghosts into the new one */
    }
    int32_t row = address < b->addresses ? b->row_of_address[address] : -1;
    if (row < 0) {
        b->counts[C_UNKNOWN_ADDRESS]++;
    }
    int32_t old = b->row;
    if (b->in_refresh && old >= 0) {
        uint64_t start = b->has_display_from ? b->display_from : b->visit_start;
        b->full[old] += (int64_t)(t - start);
    }
    if (row == 0 && old != 0) {
        if (b->in_refresh) {
            end_refresh(b, t);
        }
        memset(b->lit, 0, (size_t)b->rows * b->row_bits * sizeof *b->lit);
        memset(b->full, 0, b->rows * sizeof *b->full);
        memset(b->seen, 0, b->rows);
        b->in_refresh = 1;
        b->refresh_start = t;
    }
    if (row >= 0) {
        b->seen[row] = 1;
    }
    b->row = row;
    b->visit_start = t;
    b->has_display_from = (uint32_t)oe_on(b);
    b->display_from = t;
}

/* Brings the board to time t, integrating the light of [now, t); returns the time taken. */
static uint64_t advance(lp_board *b, uint64_t t)
{
    uint64_t now = b->counts[C_NOW_PS];
    if (t < now) {
        b->counts[C_LATE]++;
        return now;
    }
    if (t > now) {
        if (b->address_pending) {
            commit_address(b, now);
        }
        if (oe_on(b)) {
            int64_t seg = (int64_t)(t - now);
            b->counts[C_LIT_PS] += (uint64_t)seg;
            if (b->row >= 0) {
                int64_t *lit = b->lit + (size_t)b->row * b->row_bits;
                for (uint32_t i = 0; i < b->row_bits; i++) {
                    lit[i] += seg * b->latched[i];
                }
            }
        }
        b->counts[C_NOW_PS] = t;
    }
    return t;
}

void lp_board_settle(lp_board *b, uint64_t t) { advance(b, t); }

void lp_board_pin(lp_board *b, int port, int pin, int level, uint64_t t_ps)
{
    unsigned role = port >= 0 && port < 3 && pin >= 0 && pin < 16 ? b->role[port][pin] : ROLE_NONE;
    level = level != 0;
    if (role >= ROLE_ADDRESS) {
        advance(b, t_ps);
        uint32_t bit = 1u << (role - ROLE_ADDRESS);
        b->address_levels = level ? b->address_levels | bit : b->address_levels & ~bit;
        b->address_pending = 1;
        return;
    }
    if (role == ROLE_NONE) {
        return;
    }
    uint64_t t = advance(b, t_ps);
    switch (role) {
    case ROLE_SCK:
        if (level && !b->sck) { /* a bit-banged chain: MOSI sampled at the rising edge */
            clock_in(b, t);
            uint8_t bit = (uint8_t)b->mosi;
            push(b, &bit, 1);
        }
        b->sck = (uint32_t)level;
        break;
    case ROLE_MOSI:
        b->mosi = (uint32_t)level;
        break;
    case ROLE_LAT:
        if ((uint32_t)level == b->lat_active && b->lat != (uint32_t)level) {
            clock_in(b, t);
            if (oe_on(b)) {
                b->counts[C_LATCH_WHILE_LIT]++;
            }
            for (uint32_t i = 0, n = b->row_bits; i < n; i++) {
                uint32_t at = b->head + i;
                b->latched[i] = b->shift[at >= n ? at - n : at];
            }
            b->counts[C_LATCHES]++;
        }
        b->lat = (uint32_t)level;
        break;
    case ROLE_OE:
        if ((uint32_t)level == b->oe_level) {
            break;
        }
        b->oe_level = (uint32_t)level;
        if (oe_on(b)) {
            b->counts[C_PULSES]++;
            if (!b->has_display_from) {
                b->has_display_from = 1;
                b->display_from = t;
            }
        }
        break;
    default:
        break;
    }
}

/* A transfer of nbits bits (one byte each, nonzero = 1) clocked from t0, one per per_bit. */
void lp_board_shift(lp_board *b, const uint8_t *bits, uint64_t nbits, uint64_t t0, uint64_t per_bit)
{
    clock_in(b, t0); /* a transfer starts when the one before it is out */
    if (nbits == 0) {
        return;
    }
    if (b->pending_count == PENDING || b->pending_used + nbits > b->pending_capacity) {
        clock_in(b, LP_NEVER); /* no room (overlapping transfers): the oldest go in whole */
        b->counts[C_LATE]++;
    }
    if (nbits > b->pending_capacity) {
        bits += nbits - b->pending_capacity; /* only the last bits can stay in the chain */
        nbits = b->pending_capacity;
    }
    lp_transfer *e = &b->pending[b->pending_count++];
    e->t0 = t0;
    e->per_bit = per_bit ? per_bit : 1u;
    e->offset = b->pending_used;
    e->nbits = nbits;
    e->done = 0;
    for (uint64_t k = 0; k < nbits; k++) {
        b->pending_bits[e->offset + k] = bits[k] != 0;
    }
    b->pending_used += nbits;
}

/* The C models' buffered trace into the board, in the order they made it (native.py's drain). */
void lp_board_feed(lp_board *b, const lp_native *n)
{
    const lp_native_shared *s = &n->s;
    for (uint64_t i = 0; i < s->trace_count; i++) {
        const lp_trace_entry *e = &s->trace[i];
        if (e->kind == LP_TRACE_PIN) {
            lp_board_pin(b, (int)e->port, (int)e->pin, (int)e->level, e->t_ps);
        } else {
            lp_board_shift(b, s->bits + e->offset, e->nbits, e->t_ps, e->ps_per_bit);
        }
    }
}
