/* CRC-32 as in zlib (ISO-HDLC: reflected polynomial 0xEDB88320, init and final xor 0xFFFFFFFF). */
#ifndef LP_CRC32_H
#define LP_CRC32_H

#include <stddef.h>
#include <stdint.h>

/* The byte-wise table, const so that it lives in flash (1 KiB) rather than RAM. */
extern const uint32_t lp_crc32_table[256];

/* zlib-compatible: lp_crc32_update(0, p, n) == zlib.crc32(p[:n]); pass the previous result to
 * continue over more data. */
uint32_t lp_crc32_update(uint32_t crc, const uint8_t *data, size_t len);

/* The raw register, for callers that feed one byte at a time (the stream decoder): start from
 * LP_CRC32_INIT, step each byte, and the CRC is lp_crc32_final(state). Inline because it runs once
 * per received byte. */
#define LP_CRC32_INIT 0xFFFFFFFFu
static inline uint32_t lp_crc32_step(uint32_t state, uint8_t byte)
{
    return lp_crc32_table[(state ^ byte) & 0xFFu] ^ (state >> 8);
}
static inline uint32_t lp_crc32_final(uint32_t state) { return state ^ 0xFFFFFFFFu; }

#endif /* LP_CRC32_H */
