/* The host firmware: the portable core on the host port, serving the wire protocol on
 * stdin/stdout, or with --pty on a pseudo-terminal whose path it prints as the first line of
 * stdout (then the protocol never touches stdout). The scan engine runs on the host drive's virtual
 * clock, kept at wall-clock time: each turn the loop runs the scan slots that fit in the time that
 * passed, so refresh, CREDITs on frames reaching the LEDs and the blank timeout behave as on a
 * board, without the board.
 *
 * It starts through the host port's boot ROM (lp_host_boot_*). --flash FILE attaches the flash
 * file, which makes this a board with a bootloader: the bootloader logic (protocol/SPEC.md
 * section 8: erase, write, verify, which image to boot) runs on the file, and the executable
 * still runs its own built-in application when the file's image is bootable. Without --flash it
 * is a board without a bootloader, as before.
 *
 *   latpanel_fw_host [--pty] [--flash FILE]
 */
#define _DEFAULT_SOURCE /* cfmakeraw */
#define _XOPEN_SOURCE 700 /* posix_openpt, grantpt, unlockpt, ptsname */

#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "lp_core.h"
#include "lp_host.h"
#include "lp_host_drive.h"
#include "lp_port.h"

/* Scan slots run per loop turn at most: bounds the turn when the engine is slower than real time
 * (the clock then skips ahead rather than falling behind for ever). */
#define MAX_STEPS_PER_TURN 20000
#define MAX_LAG_NS 50000000ull /* 50 ms */

static uint64_t wall_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

static int open_pty(void)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
        perror("pty");
        return -1;
    }
    const char *name = ptsname(master);
    if (name == NULL) {
        perror("ptsname");
        return -1;
    }
    /* Raw on our side of the line discipline: the protocol is binary (0x00, 0x03, 0x0A ...).
     * The slave stays open here too, so that the master does not see a hang-up (EIO) between
     * clients. */
    int slave = open(name, O_RDWR | O_NOCTTY);
    if (slave >= 0) {
        struct termios t;
        if (tcgetattr(slave, &t) == 0) {
            cfmakeraw(&t);
            tcsetattr(slave, TCSANOW, &t);
        }
    }
    printf("%s\n", name);
    fflush(stdout);
    return master;
}

int main(int argc, char **argv)
{
    bool pty = false;
    const char *flash = NULL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--pty") == 0) {
            pty = true;
        } else if (strcmp(argv[i], "--flash") == 0 && i + 1 < argc) {
            flash = argv[++i];
        } else {
            fprintf(stderr, "usage: %s [--pty] [--flash FILE]\n", argv[0]);
            return 2;
        }
    }
    int rx = 0, tx = 1;
    if (pty) {
        rx = tx = open_pty();
        if (rx < 0) {
            return 1;
        }
    }
    if (flash != NULL && lp_host_flash_file(flash) != 0) {
        fprintf(stderr, "%s: cannot use it as a flash file (unreadable, or larger than %u bytes)\n", flash,
                LP_HOST_FLASH_SIZE);
        return 1;
    }
    lp_host_set_link(rx, tx);
    lp_host_drive_reset(48);
    lp_host_clock_virtual(0);
    lp_host_boot_power_on();
    uint64_t start = wall_ns();
    while (!lp_host_link_eof()) {
        struct pollfd p = {.fd = rx, .events = POLLIN};
        (void)poll(&p, 1, 1);
        uint64_t target = wall_ns() - start;
        if (target > lp_host_drive_now_ns() + MAX_LAG_NS) {
            lp_host_drive_advance(target - lp_host_drive_now_ns() - MAX_LAG_NS);
        }
        if (lp_host_boot_in_bootloader() && target > lp_host_drive_now_ns()) {
            lp_host_drive_advance(target - lp_host_drive_now_ns()); /* no scan timer runs */
        }
        for (int steps = 0; steps < MAX_STEPS_PER_TURN && lp_host_drive_now_ns() < target; steps++) {
            lp_host_drive_wait_idle(); /* the scan timer interrupt at the end of the slot */
            lp_core_scan_step();
            if (!lp_port_oe_busy()) {
                lp_host_drive_advance(1000); /* an engine with nothing to show idles 1 us */
            }
        }
        lp_host_clock_set_us((uint32_t)(lp_host_drive_now_ns() / 1000u));
        if (lp_host_boot_poll()) {
            lp_host_drive_cut(); /* the reset stopped the scan timer: the output is dark */
        }
    }
    return 0;
}
