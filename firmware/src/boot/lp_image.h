/* The installed image: the .lpfw header kept in the record sector (protocol/FIRMWARE_IMAGE.md)
 * and the checks that decide whether the slot's image may run. Shared by the bootloader and the
 * application (whose INFO reports the record's firmware version). */
#ifndef LP_IMAGE_H
#define LP_IMAGE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define LP_IMAGE_HEADER_SIZE 36u

typedef struct {
    uint16_t board_id;
    uint32_t layout_id;
    uint32_t firmware_version;
    uint32_t payload_size;
    uint32_t payload_crc;
    uint32_t load_address;
} lp_image_header;

/* Why a header was refused, in the order checked (UPDATE_BEGIN's NAK follows from it). */
typedef enum {
    LP_IMAGE_HEADER_OK = 0,
    LP_IMAGE_HEADER_BAD = -1,      /* length, magic, format version, header size, header CRC, flags */
    LP_IMAGE_HEADER_BOARD = -2,    /* board_id is not lp_port_board_id() */
    LP_IMAGE_HEADER_ADDRESS = -3,  /* load_address is not lp_port_slot_address() */
    LP_IMAGE_HEADER_SIZE_BAD = -4, /* payload_size 0 or larger than the slot */
} lp_image_header_result;

/* Parses and checks 36 header bytes against this board; fills out only on LP_IMAGE_HEADER_OK. */
lp_image_header_result lp_image_header_parse(const uint8_t *bytes, size_t len, lp_image_header *out);

typedef enum { LP_IMAGE_NONE = 0, LP_IMAGE_VALID = 1, LP_IMAGE_INVALID = 2 } lp_image_state;

/* Reads the record sector and, when it holds a header that parses, the CRC-32 of its payload in
 * the slot. record (may be NULL) is filled for VALID and INVALID. */
lp_image_state lp_image_slot_state(lp_image_header *record);

/* Bytes in the application slot (flash size minus the record sector). */
uint32_t lp_image_slot_size(void);

/* Added for the bootloader: the slot seen as SLOT lists it. */

/* Flash offset (lp_port_flash_*) of the slot's first byte: right after the record sector. */
uint32_t lp_image_slot_base(void);
/* Flash offset and size of the record sector (sector 0 of lp_port_flash_sector). */
void lp_image_record_sector(uint32_t *offset, uint32_t *size);
/* Slot sector index (sector index + 1 of the port): offset from the slot's start and size.
 * False past the last one. */
bool lp_image_slot_sector(uint32_t index, uint32_t *offset, uint32_t *size);
uint32_t lp_image_slot_sector_count(void);
/* CRC-32 of len bytes of the slot from slot_offset, read in small chunks; 0, or -1 when the range
 * is outside the slot or a read failed. */
int lp_image_slot_crc(uint32_t slot_offset, uint32_t len, uint32_t *crc);

#endif /* LP_IMAGE_H */
