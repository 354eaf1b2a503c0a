#include "lp_boot_slot.h"

#include <assert.h>
#include <stdbool.h>
#include <string.h>

#include "lp_crc32.h"
#include "lp_image.h"
#include "lp_port.h"

/* Read-back compares go through this many bytes of stack at a time. */
#define COMPARE_CHUNK 64u

static struct {
    bool active; /* an UPDATE_BEGIN was accepted since the bootloader started */
    lp_image_header header;
    uint8_t header_bytes[LP_IMAGE_HEADER_SIZE]; /* written byte for byte as the record */
} session;

void lp_boot_slot_init(void) { memset(&session, 0, sizeof session); }

static bool same(uint32_t at, const uint8_t *data, size_t len)
{
    uint8_t back[COMPARE_CHUNK];
    for (size_t done = 0; done < len;) {
        size_t n = len - done < sizeof back ? len - done : sizeof back;
        if (lp_port_flash_read(at + (uint32_t)done, back, (uint32_t)n) != 0 || memcmp(back, data + done, n) != 0) {
            return false;
        }
        done += n;
    }
    return true;
}

/* Programs len bytes at the flash offset and reads them back: false when either fails, e.g. the
 * bytes were not erased (NOR flash only clears bits). Bytes already in place are not programmed
 * again, so a resent chunk or a second UPDATE_VERIFY is harmless on every flash controller, also
 * one that refuses to program a word twice. */
static bool program(uint32_t at, const uint8_t *data, size_t len)
{
    if (same(at, data, len)) {
        return true;
    }
    return lp_port_flash_write(at, data, (uint32_t)len) == 0 && same(at, data, len);
}

lp_error lp_boot_slot_begin(const uint8_t *header, size_t len)
{
    /* A new UPDATE_BEGIN starts over, also when it is refused (whatever the reason, its length
     * too): no write may land for an image the host has moved away from. */
    session.active = false;
    if (len != LP_IMAGE_HEADER_SIZE) {
        return LP_ERR_BAD_LENGTH;
    }
    lp_image_header h;
    switch (lp_image_header_parse(header, len, &h)) {
    case LP_IMAGE_HEADER_OK: break;
    case LP_IMAGE_HEADER_BOARD: return LP_ERR_WRONG_BOARD;
    case LP_IMAGE_HEADER_SIZE_BAD: return LP_ERR_TOO_LARGE;
    case LP_IMAGE_HEADER_BAD:
    case LP_IMAGE_HEADER_ADDRESS:
    default: return LP_ERR_BAD_VALUE;
    }
    /* The record goes first: from here until UPDATE_VERIFY nothing is bootable, so a power cut in
     * between comes back to the bootloader (SPEC section 8). */
    uint32_t offset, size;
    lp_image_record_sector(&offset, &size);
    if (lp_port_flash_erase(offset, size) != 0) {
        return LP_ERR_FLASH_ERROR;
    }
    session.header = h;
    memcpy(session.header_bytes, header, LP_IMAGE_HEADER_SIZE);
    session.active = true;
    return LP_OK;
}

lp_error lp_boot_slot_erase(uint32_t offset)
{
    uint32_t at = 0, size = 0;
    bool found = false;
    for (uint32_t i = 0; !found && lp_image_slot_sector(i, &at, &size); i++) {
        found = at == offset;
    }
    if (!found) {
        return LP_ERR_BAD_OFFSET;
    }
    if (!session.active) {
        return LP_ERR_NO_UPDATE;
    }
    return lp_port_flash_erase(lp_image_slot_base() + offset, size) == 0 ? LP_OK : LP_ERR_FLASH_ERROR;
}

lp_error lp_boot_slot_write(uint32_t offset, uint32_t data_crc, const uint8_t *data, size_t len)
{
    assert(data != NULL || len == 0);
    if (len == 0) {
        return LP_ERR_BAD_LENGTH; /* SPEC: 1 <= N */
    }
    if (lp_crc32_update(0, data, len) != data_crc) {
        return LP_ERR_CHUNK_CRC;
    }
    if (!session.active) {
        return LP_ERR_NO_UPDATE;
    }
    if (offset > session.header.payload_size || len > session.header.payload_size - offset) {
        return LP_ERR_BAD_OFFSET;
    }
    return program(lp_image_slot_base() + offset, data, len) ? LP_OK : LP_ERR_FLASH_ERROR;
}

lp_error lp_boot_slot_verify(void)
{
    if (!session.active) {
        return LP_ERR_NO_UPDATE;
    }
    uint32_t crc;
    if (lp_image_slot_crc(0, session.header.payload_size, &crc) != 0 || crc != session.header.payload_crc) {
        return LP_ERR_VERIFY_FAILED;
    }
    uint32_t offset, size;
    lp_image_record_sector(&offset, &size);
    return program(offset, session.header_bytes, sizeof session.header_bytes) ? LP_OK : LP_ERR_FLASH_ERROR;
}
