/* COBS (consistent overhead byte stuffing) encoder, exactly as protocol/vectors/generate.py:
 * a run of 254 non-zero bytes closes its block with code 0xFF, and the encoding always ends with
 * a final block code (so 254 non-zero bytes encode to FF <254 bytes> 01). The decoder lives in
 * lp_decoder.h because it also checks the packet (length, CRC). */
#ifndef LP_COBS_H
#define LP_COBS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* The longest COBS encoding of n bytes, without the 0x00 delimiter: one code byte per started
 * 254-byte run. A macro for sizing static buffers, a function for everything else. */
#define LP_COBS_MAX_ENCODED(n) ((n) + 1u + (n) / 254u)
size_t lp_cobs_max_encoded(size_t n);

/* Incremental encoder writing straight into the caller's buffer, so that a packet can be encoded
 * from several pieces (header, fields, zero-copy tail, CRC) without an intermediate copy. */
typedef struct {
    uint8_t *out;
    size_t cap;
    size_t pos;      /* next free byte in out */
    size_t code_pos; /* where the current block's code byte goes, once the block is closed */
    uint8_t code;    /* 1 + number of data bytes in the current block */
    bool overflow;   /* the output did not fit: everything after this is dropped */
} lp_cobs_encoder;

void lp_cobs_encoder_init(lp_cobs_encoder *e, uint8_t *out, size_t cap);
void lp_cobs_encoder_put(lp_cobs_encoder *e, const uint8_t *data, size_t len);
/* Closes the last block; returns the encoded length, or 0 when it did not fit in cap. */
size_t lp_cobs_encoder_finish(lp_cobs_encoder *e);

/* One-shot: encodes len bytes (no delimiter) into out; returns the encoded length (>= 1), or 0
 * when it does not fit in cap. */
size_t lp_cobs_encode(const uint8_t *data, size_t len, uint8_t *out, size_t cap);

#endif /* LP_COBS_H */
