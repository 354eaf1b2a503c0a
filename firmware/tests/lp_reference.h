/* Test-only references, written to mirror protocol/vectors/generate.py rather than the codec:
 * a bitwise CRC-32 and reference_decode (whole frames, not byte at a time), for differential
 * tests and the fuzz target. They allocate nothing; the caller passes scratch space. */
#ifndef LP_REFERENCE_H
#define LP_REFERENCE_H

#include <stddef.h>
#include <stdint.h>

#include "lp_decoder.h"

uint32_t ref_crc32(const uint8_t *data, size_t len);

typedef struct {
    lp_decode_result kind;
    uint8_t type;
    uint16_t seq;
    const uint8_t *payload; /* into the scratch space */
    size_t payload_len;
} ref_event;

/* reference_decode(stream, max_payload): writes up to max events, returns how many there are.
 * scratch must hold len bytes (decoded frames are never longer than the stream). */
size_t ref_decode(const uint8_t *stream, size_t len, size_t max_payload, ref_event *events, size_t max,
                  uint8_t *scratch);

/* Feeds stream byte by byte into a fresh lp_decoder of capacity max_payload + 7 (storage of
 * exactly that size, from the caller) and compares its events with ref_decode. Returns 0 when
 * identical, else the 1-based index of the first differing event; describes it in why. */
size_t ref_compare(const uint8_t *stream, size_t len, size_t max_payload, uint8_t *storage, uint8_t *scratch,
                   ref_event *events, size_t max, char *why, size_t why_len);

#endif
