#include "lp_packet.h"

#include "lp_crc32.h"

size_t lp_packet_wire_max(size_t payload_len) { return LP_WIRE_MAX(payload_len); }

void lp_packet_begin(lp_packet_writer *w, uint8_t type, uint16_t seq, uint8_t *out, size_t cap)
{
    const uint8_t header[LP_HEADER_SIZE] = {type, (uint8_t)(seq & 0xFFu), (uint8_t)(seq >> 8)};
    lp_cobs_encoder_init(&w->cobs, out, cap);
    w->crc = 0;
    lp_packet_put(w, header, sizeof header);
}

void lp_packet_put(lp_packet_writer *w, const uint8_t *data, size_t len)
{
    w->crc = lp_crc32_update(w->crc, data, len);
    lp_cobs_encoder_put(&w->cobs, data, len);
}

size_t lp_packet_end(lp_packet_writer *w)
{
    const uint8_t crc[LP_CRC_SIZE] = {(uint8_t)w->crc, (uint8_t)(w->crc >> 8), (uint8_t)(w->crc >> 16),
                                      (uint8_t)(w->crc >> 24)};
    lp_cobs_encoder_put(&w->cobs, crc, sizeof crc);
    size_t n = lp_cobs_encoder_finish(&w->cobs);
    if (n == 0 || n >= w->cobs.cap) {
        return 0; /* no room for the data or for the delimiter */
    }
    w->cobs.out[n] = 0x00;
    return n + 1;
}

size_t lp_packet_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                        uint8_t *out, size_t cap)
{
    lp_packet_writer w;
    lp_packet_begin(&w, type, seq, out, cap);
    lp_packet_put(&w, payload, len);
    return lp_packet_end(&w);
}
