/* The virtual board (virtual_board.h). Knows nothing of lp_layout.h: all it knows is the
 * description it was given. */
#include "virtual_board.h"

#include <stdlib.h>
#include <string.h>

void vb_free(virtual_board *vb)
{
    free(vb->row_of_address);
    free(vb->target);
    free(vb->shift_reg);
    free(vb->latched);
    free(vb->lit_ns);
    free(vb->full_ns);
    free(vb->seen);
    free(vb->perceived);
    memset(vb, 0, sizeof *vb);
}

int vb_init(virtual_board *vb, uint32_t rows, uint32_t row_bits, uint32_t cells, uint32_t channels,
            uint32_t address_count, const int32_t *row_of_address, const int32_t *target)
{
    memset(vb, 0, sizeof *vb);
    if (rows == 0 || row_bits == 0 || cells == 0 || channels == 0 || address_count == 0 ||
        row_of_address == NULL || target == NULL) {
        return -1;
    }
    const size_t bits = (size_t)rows * row_bits, values = (size_t)cells * channels;
    for (uint32_t a = 0; a < address_count; a++) {
        if (row_of_address[a] < -1 || row_of_address[a] >= (int32_t)rows) {
            return -1;
        }
    }
    for (size_t k = 0; k < bits; k++) {
        if (target[k] < -1 || (target[k] >= 0 && (size_t)target[k] >= values)) {
            return -1;
        }
    }
    vb->rows = rows;
    vb->row_bits = row_bits;
    vb->cells = cells;
    vb->channels = channels;
    vb->address_count = address_count;
    vb->row_of_address = malloc(address_count * sizeof *vb->row_of_address);
    vb->target = malloc(bits * sizeof *vb->target);
    vb->shift_reg = malloc(row_bits);
    vb->latched = malloc(row_bits);
    vb->lit_ns = malloc(bits * sizeof *vb->lit_ns);
    vb->full_ns = malloc(rows * sizeof *vb->full_ns);
    vb->seen = malloc(rows);
    vb->perceived = malloc(values * sizeof *vb->perceived);
    if (!vb->row_of_address || !vb->target || !vb->shift_reg || !vb->latched || !vb->lit_ns ||
        !vb->full_ns || !vb->seen || !vb->perceived) {
        vb_free(vb);
        return -1;
    }
    memcpy(vb->row_of_address, row_of_address, address_count * sizeof *vb->row_of_address);
    memcpy(vb->target, target, bits * sizeof *vb->target);
    vb_reset(vb);
    return 0;
}

static void clear_refresh(virtual_board *vb)
{
    memset(vb->lit_ns, 0, (size_t)vb->rows * vb->row_bits * sizeof *vb->lit_ns);
    memset(vb->full_ns, 0, vb->rows * sizeof *vb->full_ns);
    memset(vb->seen, 0, vb->rows);
    vb->seen_count = 0;
}

void vb_outputs_off(virtual_board *vb)
{
    if (vb->rows == 0) {
        return;
    }
    memset(vb->shift_reg, 0, vb->row_bits);
    memset(vb->latched, 0, vb->row_bits);
    vb->row = -1;
    vb->first_pulse = true;
    vb->lit_from = vb->lit_until = vb->slot_end = 0;
    clear_refresh(vb);
    vb->in_refresh = false;
    vb->refresh_start_ns = 0;
    memset(vb->perceived, 0, (size_t)vb->cells * vb->channels * sizeof *vb->perceived);
    vb->last_refresh_ns = 0;
    vb->ev_completed = vb->ev_started = false;
}

void vb_reset(virtual_board *vb)
{
    vb_outputs_off(vb);
    vb->refreshes = vb->incomplete = 0;
    vb->violations = 0;
    vb->pulses = 0;
}

static bool lit_at(const virtual_board *vb, uint64_t t) { return t < vb->lit_until && vb->lit_from < vb->lit_until; }

void vb_settle(virtual_board *vb, uint64_t t)
{
    if (vb->lit_from >= vb->lit_until || t <= vb->lit_from) {
        return;
    }
    const uint64_t end = t < vb->lit_until ? t : vb->lit_until;
    const uint64_t seg = end - vb->lit_from;
    vb->lit_from = end;
    if (vb->row < 0) {
        return;
    }
    uint64_t *acc = &vb->lit_ns[(size_t)vb->row * vb->row_bits];
    const uint8_t *on = vb->latched;
    for (uint32_t i = 0; i < vb->row_bits; i++) {
        acc[i] += seg * on[i]; /* on[i] is 0 or 1: no branch to mispredict */
    }
}

/* The refresh that ends at t (a switch to row 0): perceived values, or counted as incomplete. */
static void end_refresh(virtual_board *vb, uint64_t t)
{
    bool complete = vb->seen_count == vb->rows;
    for (uint32_t r = 0; complete && r < vb->rows; r++) {
        complete = vb->full_ns[r] > 0;
    }
    if (!complete) {
        vb->incomplete++;
        return;
    }
    memset(vb->perceived, 0, (size_t)vb->cells * vb->channels * sizeof *vb->perceived);
    for (uint32_t r = 0; r < vb->rows; r++) {
        const double full = (double)vb->full_ns[r];
        const size_t base = (size_t)r * vb->row_bits;
        for (uint32_t i = 0; i < vb->row_bits; i++) {
            const int32_t tg = vb->target[base + i];
            if (tg >= 0) {
                /* A channel driven from two chain positions would add up; keep it bounded. */
                double v = vb->perceived[tg] + (double)vb->lit_ns[base + i] / full;
                vb->perceived[tg] = v > 1.0 ? 1.0 : v;
            }
        }
    }
    vb->refreshes++;
    vb->last_refresh_ns = t - vb->refresh_start_ns;
    vb->ev_completed = true;
}

static void on_address(void *ctx, uint64_t t, uint32_t address)
{
    virtual_board *vb = ctx;
    vb_settle(vb, t);
    if (lit_at(vb, t)) {
        vb->violations++; /* the old row's data would ghost into the new row */
    }
    const int32_t row = address < vb->address_count ? vb->row_of_address[address] : -1;
    if (row < 0) {
        vb->violations++; /* an address no row answers to */
    }
    /* One row: every address set starts a refresh (there is no other row to switch from). */
    if (row == 0 && (row != vb->row || vb->rows == 1)) {
        if (vb->in_refresh) {
            end_refresh(vb, t);
        }
        clear_refresh(vb);
        vb->in_refresh = true;
        vb->refresh_start_ns = t;
        vb->ev_started = true;
    }
    if (row >= 0 && !vb->seen[row]) {
        vb->seen[row] = 1;
        vb->seen_count++;
    }
    if (row != vb->row) {
        vb->first_pulse = true;
    }
    vb->row = row;
}

static void on_shift(void *ctx, uint64_t t, const uint8_t *bits, size_t nbits)
{
    virtual_board *vb = ctx;
    (void)t; /* the shift register is not the output: shifting never changes the light */
    const uint32_t n = vb->row_bits;
    if (nbits < n) {
        memmove(vb->shift_reg + nbits, vb->shift_reg, n - nbits);
    }
    for (size_t j = 0; j < nbits; j++) {
        const size_t index = nbits - 1u - j; /* bit j ends at chain index nbits - 1 - j */
        if (index < n) {
            vb->shift_reg[index] = (uint8_t)((bits[j / 8u] >> (j % 8u)) & 1u);
        }
    }
}

static void on_latch(void *ctx, uint64_t t)
{
    virtual_board *vb = ctx;
    vb_settle(vb, t);
    if (lit_at(vb, t)) {
        vb->violations++;
    }
    memcpy(vb->latched, vb->shift_reg, vb->row_bits);
}

static void on_oe(void *ctx, uint64_t t, uint32_t on_ns, uint32_t period_ns)
{
    virtual_board *vb = ctx;
    vb_settle(vb, t);
    if (t < vb->slot_end || on_ns > period_ns) {
        vb->violations++;
    }
    if (on_ns > period_ns) {
        on_ns = period_ns;
    }
    vb->pulses++;
    vb->lit_from = t;
    vb->lit_until = t + on_ns;
    vb->slot_end = t + period_ns;
    const bool settling = vb->first_pulse && on_ns == 0;
    vb->first_pulse = false;
    if (vb->row >= 0 && vb->in_refresh && !settling) {
        vb->full_ns[vb->row] += period_ns;
    }
}

void vb_sink(virtual_board *vb, lp_host_drive_sink *out)
{
    out->ctx = vb;
    out->address = on_address;
    out->shift = on_shift;
    out->latch = on_latch;
    out->oe = on_oe;
}
