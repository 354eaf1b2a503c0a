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

/* A link another module provides: lp_port_link_read, _write and _take_break call these (the USB
 * device core, lp_usb_host.h). lp_host_set_link and lp_host_set_link_pipe end it. */
typedef struct {
    size_t (*read)(uint8_t *buf, size_t max);
    size_t (*write)(const uint8_t *buf, size_t len);
    bool (*take_break)(void);
} lp_host_link_ops;
void lp_host_set_link_ops(const lp_host_link_ops *ops);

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

/* ---- flash: the sizes of the STM32F4's sectors 1-11 (protocol/SPEC.md section 8), record sector
 * first. The STM32F4's own region is now sectors 2-11 (its bootloader takes 0-1, for its USB
 * device): its slot (16, 64, 128 x 7 KB) is this slot without the first 16 KB sector, so every
 * sector size and boundary the boot core meets there is met here too; the file's size stays, so
 * flash files of earlier runs still open. ---- */

#define LP_HOST_FLASH_SIZE (1008u * 1024u)
#define LP_HOST_FLASH_SECTORS 11u
/* Keeps the flash in a file (created erased when missing or short; a longer file is refused);
 * NULL: in RAM (the default), erased. A flash file is what makes the host port a board with a
 * bootloader (lp_port_has_bootloader). Returns 0, or -1 when the file cannot be used. */
int lp_host_flash_file(const char *path);
/* Erases the in-RAM flash (with no file attached): a fresh board for tests. */
void lp_host_flash_clear(void);

/* ---- reset, bootloader hand-over, watchdog ---- */

/* lp_port_reset (and lp_port_reset_to_bootloader) call fn (e.g. the boot ROM re-decides once the
 * poll returned); without one they are only counted. */
void lp_host_on_reset(void (*fn)(void));
unsigned lp_host_reset_count(void);
unsigned lp_host_watchdog_kicks(void);
/* lp_port_start_application leaves this request (taken once) for the boot ROM to act on. */
bool lp_host_take_start_request(void);
/* Overrides lp_port_has_bootloader (tests of the application without a flash file):
 * -1 back to the default (true when a flash file is attached), 0 false, 1 true. */
void lp_host_set_has_bootloader(int value);

/* ---- boot ROM: what the STM32F4's sector-0 bootloader does at reset (lp_host_boot.c) ---- */

/* Power on: a pending ENTER_BOOTLOADER request is lost (as the RAM word on a board), then the
 * reset decision: with a bootloader (lp_port_has_bootloader) lp_boot_should_start_application
 * chooses between the application (lp_core_init) and the bootloader (lp_boot_init); without one
 * the application runs at once. Takes over the lp_host_on_reset hook. */
void lp_host_boot_power_on(void);
/* One main-loop turn of whichever program runs (lp_core_poll or lp_boot_poll). A reset asked for
 * during it (RESET, ENTER_BOOTLOADER) re-runs the decision, a start request (BOOT) starts the
 * application. Returns true when the program was restarted in this call: the caller resets what
 * an MCU reset resets (lp_host_drive_cut, the board's picture). */
bool lp_host_boot_poll(void);
/* True while the bootloader runs (then nobody may call lp_core_scan_step: there is no scan). */
bool lp_host_boot_in_bootloader(void);

#endif /* LP_HOST_H */
