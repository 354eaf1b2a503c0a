/* Bit-plane packing: a row's displayed codes (one per chain bit, in shift order) become the
 * row's binary-code-modulation planes, each packed like lp_port_shift takes it (LSB first in byte
 * order). Layout-independent, no allocation. */
#ifndef LP_BITPLANES_H
#define LP_BITPLANES_H

#include <stddef.h>
#include <stdint.h>

#define LP_BITPLANES_MAX_DEPTH 12u

/* Packs codes[0 .. nbits-1] (each < 2^depth, depth 1 ... 12) into depth planes: plane b occupies
 * out[b * stride .. b * stride + (nbits + 7) / 8 - 1] and holds bit b of every code, code j at
 * bit j % 8 of byte j / 8. Padding bits of the last byte are 0. stride >= (nbits + 7) / 8. */
void lp_bitplanes_pack(const uint16_t *codes, size_t nbits, unsigned depth, uint8_t *out, size_t stride);

#endif /* LP_BITPLANES_H */
