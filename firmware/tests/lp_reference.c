#include "lp_reference.h"

#include <stdio.h>
#include <string.h>

uint32_t ref_crc32(const uint8_t *data, size_t len)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int b = 0; b < 8; b++) {
            crc = (crc & 1u) ? (crc >> 1) ^ 0xEDB88320u : crc >> 1;
        }
    }
    return ~crc;
}

/* cobs_decode(frame): decoded length, or -1 when a block runs past the end. */
static long cobs_decode(const uint8_t *frame, size_t len, uint8_t *out)
{
    size_t k = 0, n = 0;
    while (k < len) {
        size_t code = frame[k];
        if (k + code > len) {
            return -1;
        }
        memcpy(out + n, frame + k + 1, code - 1);
        n += code - 1;
        k += code;
        if (code != 0xFF && k < len) {
            out[n++] = 0;
        }
    }
    return (long)n;
}

size_t ref_decode(const uint8_t *stream, size_t len, size_t max_payload, ref_event *events, size_t max,
                  uint8_t *scratch)
{
    size_t max_packet = max_payload + LP_MIN_PACKET;
    size_t count = 0, start = 0;
    for (size_t i = 0; i < len; i++) {
        if (stream[i] != 0) {
            continue;
        }
        const uint8_t *frame = stream + start;
        size_t flen = i - start;
        start = i + 1;
        if (flen == 0) {
            continue;
        }
        ref_event e = {LP_DEC_NONE, 0, 0, NULL, 0};
        long n;
        if (flen > max_packet + 1 + max_packet / 254) {
            e.kind = LP_DEC_ERR_OVERSIZE;
        } else if ((n = cobs_decode(frame, flen, scratch)) < 0) {
            e.kind = LP_DEC_ERR_FRAMING;
        } else if ((size_t)n > max_packet) {
            e.kind = LP_DEC_ERR_OVERSIZE;
        } else if ((size_t)n < LP_MIN_PACKET) {
            e.kind = LP_DEC_ERR_SHORT;
        } else {
            const uint8_t *c = scratch + n - 4;
            uint32_t sent = (uint32_t)c[0] | (uint32_t)c[1] << 8 | (uint32_t)c[2] << 16 | (uint32_t)c[3] << 24;
            if (sent != ref_crc32(scratch, (size_t)n - 4)) {
                e.kind = LP_DEC_ERR_BAD_CRC;
            } else {
                e.kind = LP_DEC_PACKET;
                e.type = scratch[0];
                e.seq = (uint16_t)(scratch[1] | scratch[2] << 8);
                e.payload = scratch + 3;
                e.payload_len = (size_t)n - LP_MIN_PACKET;
                scratch += n; /* keep this packet's bytes; the next frame decodes after them */
            }
        }
        if (count < max) {
            events[count] = e;
        }
        count++;
    }
    return count;
}

size_t ref_compare(const uint8_t *stream, size_t len, size_t max_payload, uint8_t *storage, uint8_t *scratch,
                   ref_event *events, size_t max, char *why, size_t why_len)
{
    size_t want = ref_decode(stream, len, max_payload, events, max, scratch);
    lp_decoder d;
    lp_decoder_init(&d, storage, max_payload + LP_MIN_PACKET);
    size_t got = 0;
    for (size_t i = 0; i < len; i++) {
        lp_decode_result r = lp_decoder_push(&d, stream[i]);
        if (r == LP_DEC_NONE) {
            continue;
        }
        got++;
        if (got > want) {
            snprintf(why, why_len, "extra event %d at byte %zu", (int)r, i);
            return got;
        }
        if (got > max) {
            continue; /* beyond what the caller let us compare */
        }
        const ref_event *e = &events[got - 1];
        const lp_packet *p = lp_decoder_packet(&d);
        if (r != e->kind || (r == LP_DEC_PACKET && (p->type != e->type || p->seq != e->seq ||
                                                    p->payload_len != e->payload_len ||
                                                    memcmp(p->payload, e->payload, e->payload_len) != 0))) {
            snprintf(why, why_len, "event %zu at byte %zu: decoder %d, reference %d", got - 1, i, (int)r,
                     (int)e->kind);
            return got;
        }
    }
    if (got != want) {
        snprintf(why, why_len, "decoder gives %zu events, reference %zu", got, want);
        return got + 1;
    }
    return 0;
}
