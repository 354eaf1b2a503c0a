#include "lp_image.h"

#include <assert.h>
#include <stdbool.h>

#include "lp_crc32.h"
#include "lp_port.h"

#define MAGIC 0x5746504Cu /* "LPFW" read as a little-endian u32 */
#define FORMAT_VERSION 1u
#define HEADER_CRC_SPAN 32u

/* Flash reads for the payload CRC go through this many bytes of stack at a time: small enough for
 * the bootloader's stack, large enough that a 1 MB slot is a few thousand reads. */
#define CRC_CHUNK 256u

static uint32_t get16(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8; }
static uint32_t get32(const uint8_t *p) { return get16(p) | get16(p + 2) << 16; }

/* The record sector is sector 0 of the port's region; the slot is everything after it. */
void lp_image_record_sector(uint32_t *offset, uint32_t *size)
{
    bool ok = lp_port_flash_sector(0, offset, size);
    assert(ok && "a port's flash region has at least the record sector");
    (void)ok;
}

uint32_t lp_image_slot_base(void)
{
    uint32_t offset, size;
    lp_image_record_sector(&offset, &size);
    return offset + size;
}

uint32_t lp_image_slot_size(void)
{
    uint32_t base = lp_image_slot_base();
    size_t flash = lp_port_flash_size();
    assert(flash >= base);
    return (uint32_t)(flash - base);
}

bool lp_image_slot_sector(uint32_t index, uint32_t *offset, uint32_t *size)
{
    uint32_t at;
    if (index == UINT32_MAX || !lp_port_flash_sector(index + 1u, &at, size)) {
        return false;
    }
    *offset = at - lp_image_slot_base();
    return true;
}

uint32_t lp_image_slot_sector_count(void)
{
    uint32_t n = 0, offset, size;
    while (lp_image_slot_sector(n, &offset, &size)) {
        n++;
    }
    return n;
}

lp_image_header_result lp_image_header_parse(const uint8_t *bytes, size_t len, lp_image_header *out)
{
    assert(out != NULL && (bytes != NULL || len == 0));
    /* The order of FIRMWARE_IMAGE.md and SPEC section 8: what tells another kind of file first. */
    if (len != LP_IMAGE_HEADER_SIZE || get32(bytes) != MAGIC || get16(bytes + 4) != FORMAT_VERSION ||
        get16(bytes + 6) != LP_IMAGE_HEADER_SIZE ||
        get32(bytes + 32) != lp_crc32_update(0, bytes, HEADER_CRC_SPAN) || get16(bytes + 10) != 0) {
        return LP_IMAGE_HEADER_BAD;
    }
    if (get16(bytes + 8) != lp_port_board_id()) {
        return LP_IMAGE_HEADER_BOARD;
    }
    if (get32(bytes + 28) != lp_port_slot_address()) {
        return LP_IMAGE_HEADER_ADDRESS;
    }
    uint32_t payload_size = get32(bytes + 20);
    if (payload_size == 0 || payload_size > lp_image_slot_size()) {
        return LP_IMAGE_HEADER_SIZE_BAD;
    }
    out->board_id = (uint16_t)get16(bytes + 8);
    out->layout_id = get32(bytes + 12);
    out->firmware_version = get32(bytes + 16);
    out->payload_size = payload_size;
    out->payload_crc = get32(bytes + 24);
    out->load_address = get32(bytes + 28);
    return LP_IMAGE_HEADER_OK;
}

int lp_image_slot_crc(uint32_t slot_offset, uint32_t len, uint32_t *crc)
{
    assert(crc != NULL);
    if (slot_offset > lp_image_slot_size() || len > lp_image_slot_size() - slot_offset) {
        return -1;
    }
    uint8_t buf[CRC_CHUNK];
    uint32_t at = lp_image_slot_base() + slot_offset;
    uint32_t c = 0;
    while (len > 0) {
        uint32_t n = len < CRC_CHUNK ? len : CRC_CHUNK;
        if (lp_port_flash_read(at, buf, n) != 0) {
            return -1;
        }
        c = lp_crc32_update(c, buf, n);
        at += n;
        len -= n;
        lp_port_watchdog_kick(); /* a whole slot takes a while on a board */
    }
    *crc = c;
    return 0;
}

lp_image_state lp_image_slot_state(lp_image_header *record)
{
    uint32_t offset, size;
    lp_image_record_sector(&offset, &size);
    uint8_t bytes[LP_IMAGE_HEADER_SIZE];
    lp_image_header h;
    if (lp_port_flash_read(offset, bytes, sizeof bytes) != 0 ||
        lp_image_header_parse(bytes, sizeof bytes, &h) != LP_IMAGE_HEADER_OK) {
        return LP_IMAGE_NONE; /* erased, half written or not this board's: no record */
    }
    if (record != NULL) {
        *record = h;
    }
    uint32_t crc;
    if (lp_image_slot_crc(0, h.payload_size, &crc) != 0 || crc != h.payload_crc) {
        return LP_IMAGE_INVALID;
    }
    return LP_IMAGE_VALID;
}
