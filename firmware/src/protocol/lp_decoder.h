/* Incremental packet decoder: COBS frames delimited by 0x00, one byte per call, so it can run
 * from a receive interrupt. Constant work per byte (the CRC is computed as bytes arrive, four
 * bytes behind, so the delimiter does not trigger a pass over the packet), no allocation: the
 * caller provides the storage, whose size is the largest accepted packet (max_payload + 7).
 *
 * At each delimiter the frame is judged in the order of the spec (reference_decode in
 * protocol/vectors/generate.py):
 *   1. encoded frame longer than lp_cobs_max_encoded(capacity)   -> LP_DEC_ERR_OVERSIZE
 *   2. a COBS block runs past the end of the frame                -> LP_DEC_ERR_FRAMING
 *   3. decoded length > capacity                                  -> LP_DEC_ERR_OVERSIZE
 *   4. decoded length < LP_MIN_PACKET                             -> LP_DEC_ERR_SHORT
 *   5. CRC mismatch                                               -> LP_DEC_ERR_BAD_CRC
 *   otherwise                                                     -> LP_DEC_PACKET
 * An empty frame (repeated delimiters) yields LP_DEC_NONE, and so does every non-delimiter byte.
 * A frame that has passed the encoded bound is only counted (saturating) until its delimiter. */
#ifndef LP_DECODER_H
#define LP_DECODER_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "lp_protocol.h"

/* The error results equal the protocol's error codes, so a device can put (uint8_t)result
 * straight into NAK.error or index its statistics with it. */
typedef enum {
    LP_DEC_NONE = 0,
    LP_DEC_ERR_BAD_CRC = LP_ERR_BAD_CRC,
    LP_DEC_ERR_FRAMING = LP_ERR_FRAMING,
    LP_DEC_ERR_OVERSIZE = LP_ERR_OVERSIZE,
    LP_DEC_ERR_SHORT = LP_ERR_SHORT,
    LP_DEC_PACKET = 0x40
} lp_decode_result;

/* The last decoded packet. payload points into the decoder's storage. */
typedef struct {
    uint8_t type;
    uint16_t seq;
    const uint8_t *payload;
    size_t payload_len;
} lp_packet;

/* Opaque in spirit: use the functions below. Public so that it can be allocated statically. */
typedef struct {
    uint8_t *buf;
    size_t capacity;    /* max_packet: the largest decoded packet accepted */
    size_t encoded_max; /* lp_cobs_max_encoded(capacity) */
    size_t encoded_len; /* bytes of the current frame; stops at encoded_max + 1 */
    size_t decoded_len; /* decoded bytes of the current frame, also those past capacity (not stored) */
    uint32_t crc;       /* raw CRC state over decoded bytes [0, decoded_len - 4) */
    uint8_t block_left; /* data bytes still due in the current COBS block; 0: next byte is a code */
    bool block_full;    /* the current block's code is 0xFF: no zero follows it */
    lp_packet packet;
} lp_decoder;

/* capacity = max_packet = max_payload + LP_MIN_PACKET; it must be at least LP_MIN_PACKET. */
void lp_decoder_init(lp_decoder *d, uint8_t *storage, size_t capacity);

/* Drops the frame in progress, e.g. after a transport error (a bad HID report). */
void lp_decoder_reset(lp_decoder *d);

/* Feeds one byte. After LP_DEC_PACKET the packet is available from lp_decoder_packet() until the
 * next push or reset. */
lp_decode_result lp_decoder_push(lp_decoder *d, uint8_t byte);

const lp_packet *lp_decoder_packet(const lp_decoder *d);

#endif /* LP_DECODER_H */
