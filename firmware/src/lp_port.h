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

/* True when the link lost stream bytes right after those the last lp_port_link_read returned, and
 * knows it: a USB HID report whose count is over 63 (protocol/SPEC.md section 6). The reader drops
 * its partial packet and counts a framing error, as if a delimiter had come. Cleared by the next
 * read. A port whose link can never tell (a UART: the CRC finds lost bytes) builds with
 * LP_PORT_LINK_BREAKS=0 instead of implementing it, and the core's break handling compiles away. */
#ifndef LP_PORT_LINK_BREAKS
#define LP_PORT_LINK_BREAKS 1
#endif
#if LP_PORT_LINK_BREAKS
bool lp_port_link_take_break(void);
#else
static inline bool lp_port_link_take_break(void) { return false; }
#endif

/* ---- panel drive: demultiplexer address, shift chain, latch, output enable ---- */

/* Marks the functions the scan interrupt runs, core and port, so that a port can place them where
 * they run fastest (the STM32F4 port: in SRAM, where fetches have no flash wait states). */
#ifndef LP_PORT_SCAN_CODE
#define LP_PORT_SCAN_CODE
#endif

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

/* Flash: the port's update region, offsets from its start. Sector 0 is the bootloader's record
 * sector, sectors 1... the application slot (protocol/SPEC.md section 8). NOR semantics on every
 * port: erase sets 0xFF, a write only clears bits. Return 0 on success, negative on failure. */
size_t lp_port_flash_size(void);
/* Erase sector index of the region: its offset and size. False past the last sector. */
bool lp_port_flash_sector(uint32_t index, uint32_t *offset, uint32_t *size);
/* Erases whole sectors: offset and offset + len on sector boundaries (else negative). */
int lp_port_flash_erase(uint32_t offset, uint32_t len);
int lp_port_flash_write(uint32_t offset, const uint8_t *data, uint32_t len);
int lp_port_flash_read(uint32_t offset, uint8_t *data, uint32_t len);

/* The address the application slot's first byte runs at: an image's load_address must equal it
 * (STM32F4 0x0800C000, stm32f4_memory.ld; host port 0). */
uint32_t lp_port_slot_address(void);

/* ---- bootloader hand-over ---- */

/* True when a bootloader is installed (INFO flags bit 0). */
bool lp_port_has_bootloader(void);
/* Leaves a request that survives the reset (STM32F4: a RAM word outside .data/.bss), then resets
 * into the bootloader. Does not return on a board; the host port switches once the poll returns. */
void lp_port_reset_to_bootloader(void);
/* Bootloader, at start: true once after lp_port_reset_to_bootloader (and clears the request). */
bool lp_port_take_boot_request(void);
/* Bootloader: hands over to the image in the slot (checked before by the caller). Does not return
 * on a board; the host port switches once the poll returns. */
void lp_port_start_application(void);

void lp_port_reset(void);
void lp_port_watchdog_kick(void);

#endif /* LP_PORT_H */
