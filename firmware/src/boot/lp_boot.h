/* The portable bootloader (protocol/SPEC.md section 8): decides at reset whether the application
 * slot holds a bootable image, and otherwise serves the update messages over the link. It touches
 * hardware only through lp_port.h (link, flash, reset, hand-over), so the same code runs from the
 * STM32F4's sector 0 and, on the host port, on the simulator's flash file. No malloc. */
#ifndef LP_BOOT_H
#define LP_BOOT_H

#include <stdbool.h>
#include <stdint.h>

#include "lp_image.h"

/* Bootloader version reported in its INFO: (major << 16) | (minor << 8) | patch. */
#define LP_BOOT_VERSION ((0u << 16) | (1u << 8) | 0u)

/* Added: the bootloader's INFO numbers (SPEC section 8), overridable with -D. max_payload bounds
 * FLASH_WRITE: 1032 carries 1024-byte chunks. The write window W is INFO frame_buffers and every
 * ACK's credits: the host keeps up to W FLASH_WRITEs unanswered, so a port's receive ring must
 * hold W encoded packets (about W * 1045 bytes) while a chunk is programmed, and must keep
 * receiving meanwhile; a port that cannot (the STM32F4: programming stalls its flash fetches,
 * firmware.mk) sets W to 1. */
#ifndef LP_BOOT_MAX_PAYLOAD
#define LP_BOOT_MAX_PAYLOAD 1032u
#endif
#ifndef LP_BOOT_WRITE_WINDOW
#define LP_BOOT_WRITE_WINDOW 3u
#endif

/* The reset decision: consumes a pending ENTER_BOOTLOADER request (lp_port_take_boot_request);
 * true when there was none and lp_image_slot_state() is LP_IMAGE_VALID. */
bool lp_boot_should_start_application(void);

/* Serving the update messages: init once (writes the flush delimiter), then poll continuously.
 * lp_boot_poll hands over through lp_port_start_application / lp_port_reset after BOOT / RESET
 * once the ACK is out. */
void lp_boot_init(void);
void lp_boot_poll(void);

#endif /* LP_BOOT_H */
