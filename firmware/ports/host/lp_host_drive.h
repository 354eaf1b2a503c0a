/* The host port's panel drive: lp_port_set_address / shift / latch / oe_pulse / oe_busy /
 * shift_ns_per_bit recorded on a virtual clock in nanoseconds and handed to a sink, so tests and
 * the simulator's virtual board see every signal with its time.
 *
 * Time model (what a timer + SPI/DMA board does): lp_port_shift starts at once (or when the
 * previous shift is done) and takes nbits * ns_per_bit in the background; lp_port_latch waits for
 * it (the clock moves on); lp_port_oe_pulse(on, period) lights from now to now + on and keeps
 * lp_port_oe_busy true until now + period. The clock moves only by latch waits and by
 * lp_host_drive_wait_idle / lp_host_drive_advance (the "scan timer").
 *
 * Rules of the core checked here (assert in debug builds, counted in `violations` always):
 * the address changes and latches happen only while the output is dark, a pulse never starts
 * while the previous slot is still running, on <= period. */
#ifndef LP_HOST_DRIVE_H
#define LP_HOST_DRIVE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef struct {
    void *ctx;
    /* Each may be NULL. t_ns is the virtual time at which the signal happens. */
    void (*address)(void *ctx, uint64_t t_ns, uint32_t row);
    void (*shift)(void *ctx, uint64_t t_ns, const uint8_t *bits, size_t nbits); /* t: start */
    void (*latch)(void *ctx, uint64_t t_ns);
    void (*oe)(void *ctx, uint64_t t_ns, uint32_t on_ns, uint32_t period_ns);
} lp_host_drive_sink;

typedef struct {
    uint64_t addresses, shifts, shifted_bits, latches, pulses;
    uint64_t lit_ns;     /* sum of on-times */
    uint32_t violations; /* broken rules (see above) */
} lp_host_drive_counts;

/* Back to time 0, no pulse, no shift, counts cleared, sink kept. ns_per_bit: what
 * lp_port_shift_ns_per_bit reports and shifts take (e.g. 48 for a 21 MHz SPI clock). */
void lp_host_drive_reset(uint32_t ns_per_bit);
void lp_host_drive_set_sink(const lp_host_drive_sink *sink); /* NULL: record nothing */

/* assert on a broken rule (default true); false: only count it (tests of the checks). */
void lp_host_drive_set_strict(bool strict);

uint64_t lp_host_drive_now_ns(void);
void lp_host_drive_advance(uint64_t ns);
/* An MCU reset: the scan timer and the shift stop at once and output enable is released (dark),
 * so a pulse in progress ends now; the clock, address and counts are kept (the board's time goes
 * on, unlike lp_host_drive_reset's power-on). */
void lp_host_drive_cut(void);
/* Moves the clock to the end of the running slot (no-op when none): the scan timer interrupt. */
void lp_host_drive_wait_idle(void);
/* True while the output is lit (inside a pulse's on-time). */
bool lp_host_drive_lit(void);
uint32_t lp_host_drive_address(void);
void lp_host_drive_get_counts(lp_host_drive_counts *out);

#endif /* LP_HOST_DRIVE_H */
