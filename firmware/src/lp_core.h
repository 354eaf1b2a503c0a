/* The portable core's entry points: a port's main() calls lp_core_init once, then lp_core_poll in
 * its main loop; the scan engine advances from lp_core_scan_step, which a port calls from its scan
 * timer interrupt (or, on the host port, from its simulated clock) whenever lp_port_oe_busy() has
 * gone false. The layout comes from the generated header lp_layout.h (latpanel layout export
 * --format c), chosen at build time. */
#ifndef LP_CORE_H
#define LP_CORE_H

#include <stdint.h>

/* Firmware version reported in INFO: (major << 16) | (minor << 8) | patch. */
#define LP_FIRMWARE_VERSION ((0u << 16) | (1u << 8) | 0u)

void lp_core_init(void);

/* Reads link bytes, handles complete packets, sends replies, converts presented frames, keeps the
 * blank timeout. Never blocks for long; call it continuously. */
void lp_core_poll(void);

/* One step of the scan engine: blank, set address, latch, start the next output-enable pulse,
 * shift the following bit plane. Call when the previous pulse has ended. */
void lp_core_scan_step(void);

#endif /* LP_CORE_H */
