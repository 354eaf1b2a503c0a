#include "lp_scan.h"

#include <assert.h>

uint64_t lp_scan_refresh_ns(const lp_scan_timing *t, unsigned depth)
{
    assert(depth >= 1u && depth <= 12u);
    const uint64_t shift_ns = (uint64_t)t->row_bits * t->shift_ns_per_bit;
    uint64_t row_ns = t->blank_ns;
    for (unsigned b = 0; b < depth; b++) {
        const uint64_t slot = (uint64_t)t->lsb_ns << b;
        row_ns += slot > shift_ns ? slot : shift_ns;
    }
    return row_ns * t->rows;
}

uint32_t lp_scan_refresh_hz_x100(const lp_scan_timing *t, unsigned depth)
{
    const uint64_t ns = lp_scan_refresh_ns(t, depth);
    return ns == 0u ? UINT32_MAX : (uint32_t)(100000000000ull / ns);
}

unsigned lp_scan_fit_depth(const lp_scan_timing *t, unsigned wanted, uint32_t min_hz, bool *lowered)
{
    unsigned depth = wanted;
    /* Step down one bit at a time: each step halves the longest slot, and the planes that remain
     * are still the top bits of the 16-bit levels, so the picture loses its finest steps only. */
    while (depth > 1u && lp_scan_refresh_hz_x100(t, depth) < min_hz * 100u) {
        depth--;
    }
    *lowered = depth < wanted;
    return depth;
}
