/* The simulator's virtual board: the panel electronics behind the host port's drive signals
 * (lp_host_drive.h), modelled from a board description that the host computes from the layout
 * file (host/latpanel/sim/board.py), never from the firmware's generated tables. So a firmware
 * built for one layout, shown on a board described by another (e.g. two demux entries swapped),
 * gives the picture that hardware would give: a wrong one.
 *
 * What it keeps: the shift register (chain index 0 nearest the data input; a shifted bit enters
 * at index 0 and pushes the rest one step towards the far end, so bit j of an n-bit shift ends at
 * index n - 1 - j), the latched driver outputs, the addressed row (the demultiplexer address), and
 * per row and chain index the integrated lit time in virtual nanoseconds.
 *
 * Light: while an output-enable pulse is on, every latched 1 of the addressed row lights its LED
 * channel. Lit time is integrated in segments between events, so a latch or address change inside
 * a pulse (a drive rule break, also counted here) changes the light where it happens.
 *
 * Full scale: for each row, the sum over its pulses of the pulse period (the most on-time that
 * slot could give: the period bounds it), except the settling slot: a dark pulse (on = 0) that is
 * the first pulse after an address change is the line drivers' blanking after a row switch, not
 * display time. Brightness (the on-time's share of the period) thus scales the light linearly, and
 * a channel whose bit is 1 in every plane at full duty reads 1.
 *
 * Refresh: the board knows nothing of the firmware's bit depth or plane order. A refresh is the
 * interval between two switches to the first row's address (row 0 of the description); it is
 * complete when every row of the description was addressed and had display time in it. At its end
 * the perceived value of each LED channel is its lit time / its row's full scale, in [0, 1]. The
 * interval before the first switch to row 0 is not a refresh. */
#ifndef VIRTUAL_BOARD_H
#define VIRTUAL_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "lp_host_drive.h"

typedef struct {
    /* description (owned copies) */
    uint32_t rows, row_bits, cells, channels;
    uint32_t address_count;   /* addresses 0 ... address_count - 1 are known */
    int32_t *row_of_address;  /* [address_count]: row, or -1: no row (nothing lights) */
    int32_t *target;          /* [rows * row_bits]: cell * channels + channel, or -1: no LED */

    /* electronics */
    uint8_t *shift_reg;       /* [row_bits] */
    uint8_t *latched;         /* [row_bits] */
    int32_t row;              /* addressed row, -1: none / unknown address */
    bool first_pulse;         /* no pulse since the last address change */
    uint64_t lit_from, lit_until; /* the part of the current pulse not yet integrated */
    uint64_t slot_end;        /* end of the current pulse's period */

    /* integration of the refresh in progress */
    uint64_t *lit_ns;         /* [rows * row_bits] */
    uint64_t *full_ns;        /* [rows] */
    uint8_t *seen;            /* [rows] */
    uint32_t seen_count;
    bool in_refresh;          /* the first switch to row 0 happened */
    uint64_t refresh_start_ns;

    /* results */
    double *perceived;        /* [cells * channels], the last complete refresh */
    uint64_t refreshes;       /* complete refreshes */
    uint64_t incomplete;      /* intervals between row-0 switches that missed a row */
    uint64_t last_refresh_ns; /* duration of the last complete refresh */
    uint32_t violations;      /* the board's own: latch / address change while lit, unknown address */
    uint64_t pulses;

    /* events since the last vb_take_events (at most one address change per scan step) */
    bool ev_completed;        /* a refresh completed */
    bool ev_started;          /* a refresh started (switch to row 0) */
} virtual_board;

/* Copies the description. target[r * row_bits + i]: what chain index i lights while row r is
 * addressed (cell * channels + channel) or -1. Returns 0, or -1 for a bad description / no
 * memory (the board is then empty). */
int vb_init(virtual_board *vb, uint32_t rows, uint32_t row_bits, uint32_t cells, uint32_t channels,
            uint32_t address_count, const int32_t *row_of_address, const int32_t *target);
void vb_free(virtual_board *vb);

/* Power-on: vb_outputs_off, and the counts (refreshes, incomplete ones, violations) cleared. */
void vb_reset(virtual_board *vb);
/* The drive stops (a firmware reset): registers cleared, nothing addressed, no refresh in progress
 * and none last, the picture dark; the counts are kept. */
void vb_outputs_off(virtual_board *vb);

/* The sink to hand to lp_host_drive_set_sink (its ctx is vb). */
void vb_sink(virtual_board *vb, lp_host_drive_sink *out);

/* Integrates the light up to t_ns (call before reading lit time mid-refresh; events do it). */
void vb_settle(virtual_board *vb, uint64_t t_ns);

#endif /* VIRTUAL_BOARD_H */
