/* The bootloader's update session on flash (protocol/SPEC.md section 8, UPDATE_BEGIN to
 * UPDATE_VERIFY): each step checks its request in the order the spec lists and returns the NAK
 * code, or LP_OK once the flash is changed and read back. No link, no replies: lp_boot.c answers. */
#ifndef LP_BOOT_SLOT_H
#define LP_BOOT_SLOT_H

#include <stddef.h>
#include <stdint.h>

#include "lp_protocol.h"

/* Forgets any session (bootloader start): the next steps need a new UPDATE_BEGIN. */
void lp_boot_slot_init(void);

/* UPDATE_BEGIN: checks the 36-byte header, erases the record sector, keeps the header. */
lp_error lp_boot_slot_begin(const uint8_t *header, size_t len);
/* FLASH_ERASE of the slot sector starting at offset (from the slot's start). */
lp_error lp_boot_slot_erase(uint32_t offset);
/* FLASH_WRITE: programs data at offset (from the slot's start) and reads it back. */
lp_error lp_boot_slot_write(uint32_t offset, uint32_t data_crc, const uint8_t *data, size_t len);
/* UPDATE_VERIFY: the payload's CRC against the header, then the record written and read back. */
lp_error lp_boot_slot_verify(void);

#endif /* LP_BOOT_SLOT_H */
