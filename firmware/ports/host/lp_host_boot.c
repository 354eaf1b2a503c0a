/* The host port's boot ROM (lp_host.h): the part of a board that exists before any program, i.e.
 * the reset vector. On the STM32F4 the sector-0 bootloader runs at every reset and either jumps
 * into the slot or stays; a jump or a reset never returns there. The host port has no jumps, so
 * lp_port_reset / lp_port_start_application only leave a request, and this loop acts on it once
 * the poll that asked has returned (the ACK already written stays on the wire). */
#include <stdbool.h>

#include "lp_boot.h"
#include "lp_core.h"
#include "lp_host.h"
#include "lp_port.h"

static bool in_bootloader;
static bool reset_pending;

static void on_reset(void) { reset_pending = true; }

/* The reset vector: what runs after any reset. */
static void decide(void)
{
    if (lp_port_has_bootloader() && !lp_boot_should_start_application()) {
        in_bootloader = true;
        lp_boot_init();
        return;
    }
    /* No bootloader: nobody would read a request, and a later reset must not find a stale one. */
    (void)lp_port_take_boot_request();
    in_bootloader = false;
    lp_core_init();
}

void lp_host_boot_power_on(void)
{
    lp_host_on_reset(on_reset);
    reset_pending = false;
    /* A power cut loses the request words (RAM on a board). */
    (void)lp_port_take_boot_request();
    (void)lp_host_take_start_request();
    decide();
}

bool lp_host_boot_poll(void)
{
    if (in_bootloader) {
        lp_boot_poll();
    } else {
        lp_core_poll();
    }
    if (reset_pending) {
        reset_pending = false;
        (void)lp_host_take_start_request(); /* a reset wins: the vector decides afresh */
        decide();
        return true;
    }
    if (lp_host_take_start_request()) {
        /* Only the bootloader hands over, after checking the slot (lp_boot.h); an application
         * that asked would be a bug of the core, and restarting it is what a jump would do. */
        in_bootloader = false;
        lp_core_init();
        return true;
    }
    return false;
}

bool lp_host_boot_in_bootloader(void) { return in_bootloader; }
