/* The host port's panel drive (lp_host_drive.h). */
#include "lp_host_drive.h"

#include <assert.h>
#include <string.h>

#include "lp_port.h"

static struct {
    const lp_host_drive_sink *sink;
    bool strict;
    uint32_t ns_per_bit;
    uint64_t now;
    uint64_t lit_until;   /* end of the current pulse's on-time */
    uint64_t busy_until;  /* end of the current slot */
    uint64_t shift_until; /* end of the shift in progress */
    uint32_t address;
    lp_host_drive_counts counts;
} d = {NULL, true, 48u, 0, 0, 0, 0, 0, {0, 0, 0, 0, 0, 0, 0}};

static void rule(bool ok)
{
    if (!ok) {
        d.counts.violations++;
        assert(!d.strict && "host drive: the core broke a drive rule");
    }
}

void lp_host_drive_reset(uint32_t ns_per_bit)
{
    d.ns_per_bit = ns_per_bit;
    d.now = d.lit_until = d.busy_until = d.shift_until = 0;
    d.address = 0;
    memset(&d.counts, 0, sizeof d.counts);
}

void lp_host_drive_set_sink(const lp_host_drive_sink *sink) { d.sink = sink; }
void lp_host_drive_set_strict(bool strict) { d.strict = strict; }
uint64_t lp_host_drive_now_ns(void) { return d.now; }
void lp_host_drive_advance(uint64_t ns) { d.now += ns; }

void lp_host_drive_cut(void)
{
    if (d.lit_until > d.now) {
        d.lit_until = d.now;
    }
    if (d.busy_until > d.now) {
        d.busy_until = d.now;
    }
    if (d.shift_until > d.now) {
        d.shift_until = d.now;
    }
}
bool lp_host_drive_lit(void) { return d.now < d.lit_until; }
uint32_t lp_host_drive_address(void) { return d.address; }
void lp_host_drive_get_counts(lp_host_drive_counts *out) { *out = d.counts; }

void lp_host_drive_wait_idle(void)
{
    if (d.now < d.busy_until) {
        d.now = d.busy_until;
    }
}

void lp_port_set_address(uint32_t row)
{
    rule(!lp_host_drive_lit()); /* an address change while lit ghosts the old row's data */
    d.address = row;
    d.counts.addresses++;
    if (d.sink && d.sink->address) {
        d.sink->address(d.sink->ctx, d.now, row);
    }
}

void lp_port_shift(const uint8_t *bits, size_t nbits)
{
    const uint64_t start = d.shift_until > d.now ? d.shift_until : d.now;
    d.shift_until = start + (uint64_t)nbits * d.ns_per_bit;
    d.counts.shifts++;
    d.counts.shifted_bits += nbits;
    if (d.sink && d.sink->shift) {
        d.sink->shift(d.sink->ctx, start, bits, nbits);
    }
}

void lp_port_latch(void)
{
    if (d.now < d.shift_until) {
        d.now = d.shift_until; /* the latch waits for the last bit */
    }
    rule(!lp_host_drive_lit()); /* latching while lit would show the new data for part of a slot */
    d.counts.latches++;
    if (d.sink && d.sink->latch) {
        d.sink->latch(d.sink->ctx, d.now);
    }
}

void lp_port_oe_pulse(uint32_t on_ns, uint32_t period_ns)
{
    rule(d.now >= d.busy_until && on_ns <= period_ns);
    if (on_ns > period_ns) {
        on_ns = period_ns; /* (counted above) the slot bounds the light */
    }
    d.lit_until = d.now + on_ns;
    d.busy_until = d.now + period_ns;
    d.counts.pulses++;
    d.counts.lit_ns += on_ns;
    if (d.sink && d.sink->oe) {
        d.sink->oe(d.sink->ctx, d.now, on_ns, period_ns);
    }
}

bool lp_port_oe_busy(void) { return d.now < d.busy_until; }

uint32_t lp_port_shift_ns_per_bit(void) { return d.ns_per_bit; }
