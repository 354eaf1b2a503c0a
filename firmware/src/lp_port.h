/* The port interface: everything the portable core needs from a board, and nothing more.
 * Each port (ports/host, ports/stm32f4) implements these functions; the core calls nothing else
 * that touches hardware. Expected failures return a status; misuse is a bug (assert). */
#ifndef LP_PORT_H
#define LP_PORT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Board identity reported in INFO (protocol/SPEC.md: 1 = host, 2 = STM32F405/407). */
uint16_t lp_port_board_id(void);

/* ---- link: the byte stream to the host (UART, USB CDC, or the host port's pty/pipe) ---- */

/* Copies up to max received bytes into buf without blocking; returns how many. Ports fill a
 * receive ring buffer from an interrupt or DMA; a full ring drops bytes (the decoder then sees a
 * framing or CRC error, which is reported: nothing is lost silently). */
size_t lp_port_link_read(uint8_t *buf, size_t max);

/* Queues len bytes for sending; returns how many were accepted (a port may block until all are). */
size_t lp_port_link_write(const uint8_t *buf, size_t len);

/* ---- panel drive: demultiplexer address, shift chain, latch, output enable ---- */

/* Selects a scan row: (module select bits << address_bits) | scan line. The core calls it only
 * while the output is blanked (no ghosting). */
void lp_port_set_address(uint32_t row);

/* Shifts nbits chain bits out. bits is packed LSB first in byte order; bit 0 is shifted first and
 * so ends up at the far end of the chain (chain index nbits - 1), bit nbits - 1 at chain index 0
 * (the driver nearest the data input). May return before the last bit is out; lp_port_latch waits. */
void lp_port_shift(const uint8_t *bits, size_t nbits);

/* Moves the shifted bits to the driver outputs (a latch pulse). */
void lp_port_latch(void);

/* Output enable: lights the latched row for on_ns nanoseconds (0: stays dark), then blanks, and
 * stays busy until period_ns (>= on_ns) have passed since the start: one bit-plane slot. Returns at
 * once; the port times the slot in hardware (timer one-pulse mode: period = reload, on = compare)
 * and the core shifts the next bit plane meanwhile. lp_port_oe_busy tells whether the slot is still
 * running. *Why a period:* brightness is the on-time's share of a fixed slot; without the dark rest
 * of the slot a dimmer frame would just scan faster and look as bright. */
void lp_port_oe_pulse(uint32_t on_ns, uint32_t period_ns);
bool lp_port_oe_busy(void);

/* Nanoseconds to shift one chain bit: the engine's timing model (refresh rate, lowering). */
uint32_t lp_port_shift_ns_per_bit(void);

/* ---- time, flash, reset, watchdog ---- */

/* Microseconds since boot, wrapping at 2^32. */
uint32_t lp_port_micros(void);

/* Flash for the bootloader and settings (issue 7). Offsets are relative to the port's update
 * region; return 0 on success, negative on failure. */
size_t lp_port_flash_size(void);
int lp_port_flash_erase(uint32_t offset, uint32_t len);
int lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len);
int lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len);

void lp_port_reset(void);
void lp_port_watchdog_kick(void);

#endif /* LP_PORT_H */
