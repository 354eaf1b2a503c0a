/* The simulator engine (lpsim.h). */
#include "lpsim.h"

#include <stdlib.h>
#include <string.h>

#include "lp_boot.h"
#include "lp_core.h"
#include "lp_device.h"
#include "lp_display.h"
#include "lp_display_map.h"
#include "lp_host.h"
#include "lp_host_drive.h"
#include "lp_layout.h"
#include "lp_port.h"
#include "lp_usb.h"
#include "lp_usb_host.h"
#include "virtual_board.h"

/* An engine with nothing to show idles this long before the next scan step (as main.c). */
#define IDLE_NS 1000u
/* The bootloader's main loop runs this often in virtual time: it has no scan, and nothing it does
 * depends on finer steps (a byte at 2 Mbaud takes 5 us). */
#define BOOT_POLL_NS 10000u
/* Device -> host bytes are moved out of the port's bounded pipe into an unbounded queue once the
 * pipe is this full, so a host that reads rarely never makes the firmware's writes short. */
#define DRAIN_AT (LP_HOST_PIPE_SIZE / 2u)

static struct {
    bool on;
    uint32_t ns_per_bit;
    virtual_board vb;
    lp_host_drive_sink sink;
    int32_t current_frame_id; /* frame id of the refresh in progress (status at its start) */
    int32_t last_frame_id;    /* of the last complete refresh */
    uint8_t *rx;              /* device -> host overflow queue */
    size_t rx_len, rx_cap, rx_head;
    bool usb;                 /* the link is the USB device (lpsim_usb_attach) */
    uint32_t usb_attachments;
} s;

static const lp_usb_identity app_identity = LP_USB_LAYOUT_IDENTITY;
static const lp_usb_identity boot_identity = {"latpanel bootloader", 0u, LP_USB_BCD_VERSION(LP_BOOT_VERSION)};

/* A program starts: a fresh USB device on the bus, naming that program (lpsim.h). */
static void usb_program_started(void)
{
    if (s.usb) {
        lp_usb_host_init(lp_host_boot_in_bootloader() ? &boot_identity : &app_identity);
        s.usb_attachments++;
    }
}

uint32_t lpsim_fw_layout_id(void) { return LP_LAYOUT_ID; }
uint32_t lpsim_fw_cells(void) { return LP_CELLS_TOTAL; }
uint32_t lpsim_fw_rows(void) { return LP_DISPLAY_ROWS; }
uint32_t lpsim_fw_row_bits(void) { return LP_DISPLAY_ROW_BITS; }

/* Power on: every component from scratch, the link's queues emptied (what was in flight is lost
 * with the power), then the boot ROM's reset vector. */
static void power_on(void)
{
    lp_host_drive_reset(s.ns_per_bit);
    lp_host_drive_set_strict(false); /* count broken rules (stats), never abort the host process */
    vb_reset(&s.vb);
    vb_sink(&s.vb, &s.sink);
    lp_host_drive_set_sink(&s.sink);
    lp_host_set_link_pipe();
    lp_host_clock_virtual(0);
    s.current_frame_id = s.last_frame_id = -1;
    s.rx_len = s.rx_head = 0;
    lp_host_boot_power_on();
    usb_program_started();
}

/* A firmware reset (RESET, ENTER_BOOTLOADER, BOOT) after the boot ROM restarted the program: the
 * MCU's timers stop, output enable is released, so the panel goes dark and no refresh is in
 * progress. The link keeps what is on the wire (the ACK that asked for the reset), the board its
 * counts, the clock its time. */
static void firmware_reset(void)
{
    lp_host_drive_cut();
    vb_outputs_off(&s.vb);
    s.current_frame_id = s.last_frame_id = -1;
    usb_program_started();
}

int lpsim_flash_file(const char *path) { return lp_host_flash_file(path); }
uint32_t lpsim_flash_size(void) { return LP_HOST_FLASH_SIZE; }

int lpsim_in_bootloader(void) { return s.on && lp_host_boot_in_bootloader() ? 1 : 0; }

/* Everything but the flash file, which lpsim_create keeps (it is attached before). */
static void teardown(void)
{
    if (s.on) {
        lp_host_drive_set_sink(NULL);
    }
    vb_free(&s.vb);
    free(s.rx);
    memset(&s, 0, sizeof s);
}

int lpsim_create(uint32_t ns_per_bit, uint32_t rows, uint32_t row_bits, uint32_t cells, uint32_t channels,
                 uint32_t address_count, const int32_t *row_of_address, const int32_t *target)
{
    teardown();
    if (ns_per_bit == 0 || vb_init(&s.vb, rows, row_bits, cells, channels, address_count, row_of_address, target) != 0) {
        return -1;
    }
    s.ns_per_bit = ns_per_bit;
    s.on = true;
    power_on();
    return 0;
}

void lpsim_reset(void)
{
    if (s.on) {
        power_on();
    }
}

void lpsim_destroy(void)
{
    teardown();
    (void)lp_host_flash_file(NULL); /* closes the file: what was written is in it already */
}

size_t lpsim_write(const uint8_t *bytes, size_t len) { return s.on ? lp_host_pipe_send(bytes, len) : 0; }
size_t lpsim_unread(void) { return s.on ? lp_host_pipe_unread() : 0; }

static void drain(void)
{
    size_t pending = lp_host_pipe_pending();
    if (pending == 0) {
        return;
    }
    if (s.rx_head > 0 && s.rx_head == s.rx_len) {
        s.rx_head = s.rx_len = 0;
    }
    if (s.rx_len + pending > s.rx_cap) {
        size_t cap = s.rx_cap ? s.rx_cap : LP_HOST_PIPE_SIZE;
        while (cap < s.rx_len + pending) {
            cap *= 2u;
        }
        uint8_t *p = realloc(s.rx, cap);
        if (p == NULL) {
            return; /* the pipe keeps them */
        }
        s.rx = p;
        s.rx_cap = cap;
    }
    s.rx_len += lp_host_pipe_recv(s.rx + s.rx_len, pending);
}

size_t lpsim_read(uint8_t *buf, size_t max)
{
    if (!s.on) {
        return 0;
    }
    size_t n = 0;
    if (s.rx_len > s.rx_head) {
        n = s.rx_len - s.rx_head < max ? s.rx_len - s.rx_head : max;
        memcpy(buf, s.rx + s.rx_head, n);
        s.rx_head += n;
    }
    return n + lp_host_pipe_recv(buf + n, max - n);
}

static bool poll_core(void)
{
    lp_host_clock_set_us((uint32_t)(lp_host_drive_now_ns() / 1000u));
    const bool reset = lp_host_boot_poll();
    if (reset) {
        firmware_reset();
    }
    if (lp_host_pipe_pending() >= DRAIN_AT) {
        drain();
    }
    return reset;
}

void lpsim_usb_attach(void)
{
    if (s.on && !s.usb) {
        s.usb = true;
        usb_program_started();
    }
}

uint32_t lpsim_usb_attachments(void) { return s.usb_attachments; }

int lpsim_poll(void) { return s.on && poll_core() ? 1 : 0; }

/* After a scan step: the board's refresh events, with the firmware's view of what it shows. */
static bool board_events(void)
{
    bool completed = s.vb.ev_completed;
    if (completed) {
        s.last_frame_id = s.current_frame_id;
    }
    if (s.vb.ev_started) {
        /* The engine took this refresh's buffer at the previous step (the end of the last one),
         * so the status now describes the refresh that starts. */
        lp_display_status st;
        lp_display_get_status(&st);
        s.current_frame_id = st.frames_shown > 0 ? (int32_t)st.shown_frame_id : -1;
    }
    s.vb.ev_completed = s.vb.ev_started = false;
    return completed;
}

int lpsim_advance_to(uint64_t target, int stop_on_refresh)
{
    if (!s.on) {
        return 0;
    }
    while (lp_host_drive_now_ns() < target) {
        if (lp_host_boot_in_bootloader()) { /* no scan: only time passes and the loop runs */
            const uint64_t left = target - lp_host_drive_now_ns();
            lp_host_drive_advance(left < BOOT_POLL_NS ? left : BOOT_POLL_NS);
            poll_core();
            continue;
        }
        if (lp_port_oe_busy()) {
            if (s.vb.slot_end > target) {
                lp_host_drive_advance(target - lp_host_drive_now_ns());
                poll_core();
                break;
            }
            lp_host_drive_wait_idle(); /* the scan timer interrupt at the end of the slot */
        }
        lp_core_scan_step();
        if (!lp_port_oe_busy()) {
            lp_host_drive_advance(IDLE_NS);
        }
        const bool refreshed = board_events();
        poll_core();
        if (refreshed && stop_on_refresh) {
            return 1;
        }
    }
    return 0;
}

uint64_t lpsim_now_ns(void) { return lp_host_drive_now_ns(); }

size_t lpsim_perceived(double *out, size_t max)
{
    const size_t n = (size_t)s.vb.cells * s.vb.channels;
    if (!s.on || max < n) {
        return 0;
    }
    memcpy(out, s.vb.perceived, n * sizeof *out);
    return n;
}

uint64_t lpsim_refreshes(void) { return s.vb.refreshes; }
int32_t lpsim_last_refresh_frame_id(void) { return s.last_frame_id; }

void lpsim_stats(lpsim_stats_t *out)
{
    memset(out, 0, sizeof *out);
    if (!s.on) {
        return;
    }
    lp_host_drive_counts c;
    lp_host_drive_get_counts(&c);
    lp_msg_stats st;
    memset(&st, 0, sizeof st); /* the bootloader has no display: no frame counts, all 0 here */
    lp_display_status ds;
    memset(&ds, 0, sizeof ds);
    if (!lp_host_boot_in_bootloader()) {
        lp_device_stats(&st);
        lp_display_get_status(&ds);
    }
    out->now_ns = lp_host_drive_now_ns();
    out->refreshes = s.vb.refreshes;
    out->incomplete_refreshes = s.vb.incomplete;
    out->last_refresh_ns = s.vb.last_refresh_ns;
    out->pulses = c.pulses;
    out->lit_ns = c.lit_ns;
    out->drive_violations = c.violations;
    out->board_violations = s.vb.violations;
    out->frames_received = st.frames_received;
    out->frames_shown = st.frames_shown;
    out->frames_dropped = st.frames_dropped;
    out->crc_errors = st.crc_errors;
    out->frame_crc_errors = st.frame_crc_errors;
    out->framing_errors = st.framing_errors;
    out->naks_sent = st.naks_sent;
    out->refresh_hz_x100 = st.refresh_hz_x100;
    out->shown_frame_crc = st.shown_frame_crc;
    out->shown_frame_id = st.shown_frame_id;
    out->bit_depth = st.bit_depth;
    out->brightness = st.brightness;
    out->flags = st.flags;
    out->credits = st.credits;
    out->draw_ma = ds.draw_ma;
    out->budget_ma = ds.budget_ma;
}
