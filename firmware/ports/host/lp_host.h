/* The host port's own controls (besides lp_port.h): where the link goes, the clock, flash, reset.
 * Used by the host firmware (main.c), the simulator and the tests; the core never includes it. */
#ifndef LP_HOST_H
#define LP_HOST_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* ---- link ---- */

/* The link reads rx_fd (polled, never blocking) and writes tx_fd (blocking until all is out, or
 * a write error). E.g. 0 and 1 for stdin/stdout, or a pty master twice. */
void lp_host_set_link(int rx_fd, int tx_fd);

/* True once rx_fd reached end of file or failed (the host went away). */
bool lp_host_link_eof(void);

/* In-memory mode (the default): two bounded byte queues, host -> device and device -> host. */
#define LP_HOST_PIPE_SIZE 65536u
void lp_host_set_link_pipe(void);      /* selects it and empties both directions */
size_t lp_host_pipe_send(const uint8_t *bytes, size_t len); /* to the device; returns bytes taken */
size_t lp_host_pipe_recv(uint8_t *buf, size_t max);        /* from the device */
size_t lp_host_pipe_pending(void);     /* device -> host bytes waiting */
size_t lp_host_pipe_unread(void);      /* host -> device bytes the device has not read yet */
/* The device's writes accept at most this many more bytes, then short writes (tests of the
 * transmit flush); SIZE_MAX: no limit (the default). */
void lp_host_pipe_tx_limit(size_t bytes);

/* ---- clock ---- */

/* Virtual (the default, starting at 0): lp_port_micros returns what was set; tests and the host
 * firmware advance it. Monotonic: CLOCK_MONOTONIC since the switch. */
void lp_host_clock_virtual(uint32_t start_us);
void lp_host_clock_monotonic(void);
void lp_host_clock_set_us(uint32_t us);
void lp_host_clock_advance_us(uint32_t us);

/* ---- flash (issue 7 will use it) ---- */

#define LP_HOST_FLASH_SIZE (256u * 1024u)
/* Keeps the flash in a file (created erased when missing or short); NULL: in RAM (the default).
 * Returns 0, or -1 when the file cannot be opened. */
int lp_host_flash_file(const char *path);

/* ---- reset, watchdog ---- */

/* lp_port_reset calls fn (e.g. main re-initialises the core once the poll returned); without
 * one it is only counted. */
void lp_host_on_reset(void (*fn)(void));
unsigned lp_host_reset_count(void);
unsigned lp_host_watchdog_kicks(void);

#endif /* LP_HOST_H */
