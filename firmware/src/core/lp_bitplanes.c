#include "lp_bitplanes.h"

#include <assert.h>

/* An 8 x 8 bit-matrix transpose in two 32-bit words (Hacker's Delight, transpose8): bytes a[0..7]
 * in, out[b] = the byte whose bit k is bit b of a[k]. Three swap stages instead of 64 single-bit
 * moves: about 30 ALU operations per 8 codes and plane byte, which is what makes converting a
 * whole frame per refresh (temporal dithering) affordable on a Cortex-M4. */
static void transpose8(const uint8_t a[8], uint8_t out[8])
{
    /* Row i of the Hacker's Delight matrix is a[7 - i] and column j is bit 7 - j, so its output
     * row j is our plane 7 - j. */
    uint32_t x = ((uint32_t)a[7] << 24) | ((uint32_t)a[6] << 16) | ((uint32_t)a[5] << 8) | a[4];
    uint32_t y = ((uint32_t)a[3] << 24) | ((uint32_t)a[2] << 16) | ((uint32_t)a[1] << 8) | a[0];
    uint32_t t;
    t = (x ^ (x >> 7)) & 0x00AA00AAu;
    x = x ^ t ^ (t << 7);
    t = (y ^ (y >> 7)) & 0x00AA00AAu;
    y = y ^ t ^ (t << 7);
    t = (x ^ (x >> 14)) & 0x0000CCCCu;
    x = x ^ t ^ (t << 14);
    t = (y ^ (y >> 14)) & 0x0000CCCCu;
    y = y ^ t ^ (t << 14);
    t = (x & 0xF0F0F0F0u) | ((y >> 4) & 0x0F0F0F0Fu);
    y = ((x << 4) & 0xF0F0F0F0u) | (y & 0x0F0F0F0Fu);
    x = t;
    out[7] = (uint8_t)(x >> 24);
    out[6] = (uint8_t)(x >> 16);
    out[5] = (uint8_t)(x >> 8);
    out[4] = (uint8_t)x;
    out[3] = (uint8_t)(y >> 24);
    out[2] = (uint8_t)(y >> 16);
    out[1] = (uint8_t)(y >> 8);
    out[0] = (uint8_t)y;
}

void lp_bitplanes_pack(const uint16_t *codes, size_t nbits, unsigned depth, uint8_t *out, size_t stride)
{
    assert(depth >= 1u && depth <= LP_BITPLANES_MAX_DEPTH);
    assert(stride >= (nbits + 7u) / 8u);
    const unsigned low = depth < 8u ? depth : 8u;
    for (size_t g = 0; g * 8u < nbits; g++) {
        uint8_t lo[8], hi[8], planes[8];
        for (unsigned k = 0; k < 8u; k++) {
            const size_t j = g * 8u + k;
            const uint16_t c = j < nbits ? codes[j] : 0u; /* padding bits shift as 0 */
            assert(c >> depth == 0u);
            lo[k] = (uint8_t)c;
            hi[k] = (uint8_t)(c >> 8);
        }
        transpose8(lo, planes);
        for (unsigned b = 0; b < low; b++) {
            out[b * stride + g] = planes[b];
        }
        if (depth > 8u) {
            transpose8(hi, planes);
            for (unsigned b = 8; b < depth; b++) {
                out[b * stride + g] = planes[b - 8u];
            }
        }
    }
}
