/* The scan engine's timing model, shared by the engine (bit-depth lowering, reported refresh
 * rate), the tests (which measure the same figure on the host drive's virtual clock) and the
 * benchmark. Layout-independent; integers only.
 *
 * One row is: a blank slot of blank_ns (the address changes, the row's first plane is latched,
 * the output stays dark so the line drivers settle: no ghosting), then one slot per bit plane b
 * of lsb_ns << b. The next plane is shifted during the current slot, so a slot lasts
 * max(lsb_ns << b, row_bits * shift_ns_per_bit): short low planes are shift-limited.
 * Refresh period = rows * (blank_ns + sum over b of that max). */
#ifndef LP_SCAN_H
#define LP_SCAN_H

#include <stdbool.h>
#include <stdint.h>

/* The minimum refresh rate the engine keeps by lowering the bit depth. 200 Hz: below that a
 * multiplexed panel flickers visibly in peripheral vision and on camera; override with -D. */
#ifndef LP_SCAN_MIN_REFRESH_HZ
#define LP_SCAN_MIN_REFRESH_HZ 200u
#endif

typedef struct {
    uint32_t rows;              /* rows per refresh (scan lines, x modules with select addressing) */
    uint32_t row_bits;          /* bits shifted per plane */
    uint32_t shift_ns_per_bit;  /* lp_port_shift_ns_per_bit() */
    uint32_t lsb_ns;
    uint32_t blank_ns;
} lp_scan_timing;

/* Nanoseconds of one refresh at the given depth (1 ... 12). */
uint64_t lp_scan_refresh_ns(const lp_scan_timing *t, unsigned depth);

/* Refresh rate x 100 at the given depth (rounded down). */
uint32_t lp_scan_refresh_hz_x100(const lp_scan_timing *t, unsigned depth);

/* The largest depth <= wanted that reaches min_hz (x 1, whole Hz); 1 if none does. *lowered tells
 * whether it is below wanted (STATS flag: never lowered silently). */
unsigned lp_scan_fit_depth(const lp_scan_timing *t, unsigned wanted, uint32_t min_hz, bool *lowered);

#endif /* LP_SCAN_H */
