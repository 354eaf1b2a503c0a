/* The simulator engine: the real firmware core (built for one layout: lp_layout.h) on the host
 * port, with its link as the host port's in-memory pipe and its drive signals going to the virtual
 * board (virtual_board.h), all on the host drive's virtual nanosecond clock. Built as a shared
 * library per layout (make sim-lib LAYOUT=...: build/sim/NAME/liblpsim.so) and driven from Python
 * through ctypes (host/latpanel/sim/engine.py). The firmware keeps static state: one simulated
 * panel per loaded copy of the library; one thread at a time.
 *
 * Time: lpsim_advance runs what ports/host/main.c runs, on virtual time only: whenever the
 * output-enable slot is idle the scan timer fires (lp_core_scan_step), and between scan steps
 * the main loop runs (lp_core_poll with lp_port_micros = virtual time / 1000). Conversion and
 * packet handling take no virtual time (on a board they run while the scan interrupt lights the
 * LEDs; the engine's refresh timing does not depend on them). */
#ifndef LPSIM_H
#define LPSIM_H

#include <stddef.h>
#include <stdint.h>

/* The firmware's build-time view of its layout (to check a board description against). */
uint32_t lpsim_fw_layout_id(void);
uint32_t lpsim_fw_cells(void);
uint32_t lpsim_fw_rows(void);
uint32_t lpsim_fw_row_bits(void);

/* The flash file (lp_host_flash_file): attach before lpsim_create / lpsim_reset, which power on
 * through the boot ROM. With a file the board has a bootloader, whose logic (erase, write,
 * verify, which image to boot, the INFO it reports) runs on the file; the program it starts is
 * this library's built-in application. Created erased when missing (a board with a bootloader
 * and no application). NULL detaches (no bootloader, the flash in RAM, erased). Returns 0, or -1
 * when the file cannot be used (cannot be opened or created, or larger than a flash file). */
int lpsim_flash_file(const char *path);
/* Bytes in a flash file (LP_HOST_FLASH_SIZE). */
uint32_t lpsim_flash_size(void);
/* 1 while the bootloader runs (then the panel is dark: there is no scan), else 0. */
int lpsim_in_bootloader(void);

/* Gives the board description (see vb_init) and powers everything on: drive clock at 0 with
 * ns_per_bit per shifted bit, virtual clock 0, empty pipes, then the boot ROM (lp_host.h:
 * lp_host_boot_power_on), which starts the application or the bootloader. A firmware reset later
 * (RESET, ENTER_BOOTLOADER, BOOT) goes through the boot ROM again: the picture goes dark and the
 * refresh in progress is dropped, but the pipes keep their bytes (the ACK before the reset is on
 * the wire) and the clock runs on. Returns 0, or -1 when the description is unusable (the
 * simulator is then off: every other call is a no-op). */
int lpsim_create(uint32_t ns_per_bit, uint32_t rows, uint32_t row_bits, uint32_t cells, uint32_t channels,
                 uint32_t address_count, const int32_t *row_of_address, const int32_t *target);
/* Power cycle with the same board (a reset button): pipes emptied, clock at 0, a pending
 * ENTER_BOOTLOADER request lost, the flash (file) kept. */
void lpsim_reset(void);
/* Off; also detaches the flash file. */
void lpsim_destroy(void);

/* Host -> device bytes; returns how many the link took (its queue holds LP_HOST_PIPE_SIZE). */
size_t lpsim_write(const uint8_t *bytes, size_t len);
/* Device -> host bytes available now (at most max). */
size_t lpsim_read(uint8_t *buf, size_t max);
/* Host -> device bytes the firmware has not read yet. */
size_t lpsim_unread(void);

/* Runs until the virtual clock reaches target_ns (it may end slightly past: a latch waits for its
 * shift). With stop_on_refresh, returns 1 as soon as a refresh completed (the clock is then at
 * that refresh's end, before target_ns), else 0. In the bootloader only time passes and its main
 * loop runs (every 10 us of virtual time); after BOOT the scan starts again. */
int lpsim_advance_to(uint64_t target_ns, int stop_on_refresh);
uint64_t lpsim_now_ns(void);

/* The last complete refresh: perceived values, cell-major (cell * channels + channel). Returns
 * how many values were written (cells * channels, or 0 when max is too small). */
size_t lpsim_perceived(double *out, size_t max);
uint64_t lpsim_refreshes(void);
/* frame_id shown during the last complete refresh (the firmware's status when it started), or -1
 * when no frame had been shown yet. */
int32_t lpsim_last_refresh_frame_id(void);

typedef struct {
    uint64_t now_ns;
    uint64_t refreshes;           /* complete refreshes the board saw */
    uint64_t incomplete_refreshes;
    uint64_t last_refresh_ns;     /* duration of the last complete one (0: none yet) */
    uint64_t pulses, lit_ns;      /* drive counts */
    uint32_t drive_violations;    /* lp_host_drive's rule checks */
    uint32_t board_violations;    /* the board's own (virtual_board.h) */
    /* firmware STATS (all 0 while the bootloader runs) */
    uint32_t frames_received, frames_shown, frames_dropped;
    uint32_t crc_errors, frame_crc_errors, framing_errors, naks_sent;
    uint32_t refresh_hz_x100;     /* what the firmware reports */
    uint32_t shown_frame_crc;
    uint16_t shown_frame_id;
    uint8_t bit_depth, brightness, flags;
    uint8_t credits;              /* free receive buffers: the host's credits as STATS reports them */
    /* the display's power figures (lp_display_status; not in STATS): the current the frame on the
     * LEDs draws by the firmware's estimate, after brightness and the power cap, and the budget it
     * is limited to (all 0 while the bootloader runs, as STATS) */
    uint32_t draw_ma, budget_ma;
} lpsim_stats_t;

void lpsim_stats(lpsim_stats_t *out);

/* ---- USB: the board's link as its USB device (firmware/src/usb on lp_usb_host.h's controller) ----
 * lpsim_usb_attach makes the firmware's USB device core the board's link instead of the pipe
 * (lpsim_write / lpsim_read then carry nothing): the host side drives it through lp_usb_host_*,
 * which this library exports. A program start (power on, and every firmware reset: RESET,
 * ENTER_BOOTLOADER, BOOT) attaches a fresh device, as a board's reset drops it off the bus and
 * the host enumerates it again: lpsim_usb_attachments counts them, so the host side sees that
 * its device went away. The application's strings name the layout (LP_USB_LAYOUT_IDENTITY), the
 * bootloader's "latpanel bootloader" (no layout id: it serves whatever image it is given).
 * Stays attached until lpsim_destroy or lpsim_create. */
void lpsim_usb_attach(void);
uint32_t lpsim_usb_attachments(void);
/* Runs the firmware's main loop once, with no virtual time passing (packet handling takes none in
 * this model, see the top): what a board's main loop does while the scan interrupt lights the
 * LEDs, between two USB transactions. Returns 1 when it ended in a firmware reset. */
int lpsim_poll(void);

#endif /* LPSIM_H */
