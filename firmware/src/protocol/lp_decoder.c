#include "lp_decoder.h"

#include <assert.h>

#include "lp_cobs.h"
#include "lp_crc32.h"

static void start_frame(lp_decoder *d)
{
    d->encoded_len = 0;
    d->decoded_len = 0;
    d->crc = LP_CRC32_INIT;
    d->block_left = 0;
    d->block_full = false;
}

void lp_decoder_init(lp_decoder *d, uint8_t *storage, size_t capacity)
{
    assert(d != NULL && storage != NULL);
    assert(capacity >= LP_MIN_PACKET);
    /* Keeps encoded_max + 1 from overflowing; no real capacity comes near. */
    assert(capacity <= SIZE_MAX / 2);
    d->buf = storage;
    d->capacity = capacity;
    d->encoded_max = lp_cobs_max_encoded(capacity);
    d->packet.type = 0;
    d->packet.seq = 0;
    d->packet.payload = storage;
    d->packet.payload_len = 0;
    start_frame(d);
}

void lp_decoder_reset(lp_decoder *d) { start_frame(d); }

/* One decoded byte. Bytes past capacity are only counted: the frame will be OVERSIZE (or FRAMING,
 * which the spec checks first), so their values no longer matter. The CRC trails by four bytes
 * because the last four decoded bytes are the CRC itself. */
static void emit(lp_decoder *d, uint8_t byte)
{
    size_t n = d->decoded_len;
    if (n < d->capacity) {
        d->buf[n] = byte;
        if (n >= LP_CRC_SIZE) {
            d->crc = lp_crc32_step(d->crc, d->buf[n - LP_CRC_SIZE]);
        }
    }
    d->decoded_len = n + 1;
}

static lp_decode_result end_frame(lp_decoder *d)
{
    if (d->encoded_len == 0) {
        return LP_DEC_NONE;
    }
    if (d->encoded_len > d->encoded_max) {
        return LP_DEC_ERR_OVERSIZE;
    }
    if (d->block_left != 0) {
        return LP_DEC_ERR_FRAMING;
    }
    size_t n = d->decoded_len;
    if (n > d->capacity) {
        return LP_DEC_ERR_OVERSIZE;
    }
    if (n < LP_MIN_PACKET) {
        return LP_DEC_ERR_SHORT;
    }
    const uint8_t *c = d->buf + n - LP_CRC_SIZE;
    uint32_t sent = (uint32_t)c[0] | (uint32_t)c[1] << 8 | (uint32_t)c[2] << 16 | (uint32_t)c[3] << 24;
    if (sent != lp_crc32_final(d->crc)) {
        return LP_DEC_ERR_BAD_CRC;
    }
    d->packet.type = d->buf[0];
    d->packet.seq = (uint16_t)(d->buf[1] | d->buf[2] << 8);
    d->packet.payload = d->buf + LP_HEADER_SIZE;
    d->packet.payload_len = n - LP_MIN_PACKET;
    return LP_DEC_PACKET;
}

lp_decode_result lp_decoder_push(lp_decoder *d, uint8_t byte)
{
    if (byte == 0) {
        lp_decode_result r = end_frame(d);
        start_frame(d);
        return r;
    }
    if (d->encoded_len > d->encoded_max) {
        return LP_DEC_NONE; /* already oversize: wait for the delimiter in bounded memory */
    }
    if (++d->encoded_len > d->encoded_max) {
        return LP_DEC_NONE;
    }
    if (d->block_left == 0) {
        /* A code byte. Between blocks COBS implies a zero, unless the previous block was full. */
        if (d->encoded_len > 1 && !d->block_full) {
            emit(d, 0);
        }
        d->block_left = (uint8_t)(byte - 1u);
        d->block_full = byte == 0xFF;
    } else {
        emit(d, byte);
        d->block_left--;
    }
    return LP_DEC_NONE;
}

const lp_packet *lp_decoder_packet(const lp_decoder *d) { return &d->packet; }
