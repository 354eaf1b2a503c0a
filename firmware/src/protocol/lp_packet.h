/* Packet encoder: header (type, seq LE) + payload + CRC-32 LE, COBS-encoded, then the 0x00
 * delimiter, written into a caller buffer. */
#ifndef LP_PACKET_H
#define LP_PACKET_H

#include <stddef.h>
#include <stdint.h>

#include "lp_cobs.h"
#include "lp_protocol.h"

/* Wire bytes (COBS + delimiter) of a packet with a payload of n bytes, at most. */
#define LP_WIRE_MAX(payload_len) (LP_COBS_MAX_ENCODED(LP_MAX_PACKET(payload_len)) + 1u)
size_t lp_packet_wire_max(size_t payload_len);

/* Encodes one packet; returns the number of bytes written including the delimiter (>= 9), or 0
 * when it does not fit in cap (the buffer contents are then unspecified). */
size_t lp_packet_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                        uint8_t *out, size_t cap);

/* The same in pieces: begin, any number of puts (the payload), end. Lets a message be encoded
 * from its fields and a zero-copy tail without assembling the payload first. */
typedef struct {
    lp_cobs_encoder cobs;
    uint32_t crc; /* zlib-style running CRC of header and payload so far */
} lp_packet_writer;

void lp_packet_begin(lp_packet_writer *w, uint8_t type, uint16_t seq, uint8_t *out, size_t cap);
void lp_packet_put(lp_packet_writer *w, const uint8_t *data, size_t len);
/* Returns the wire length including the delimiter, or 0 when it did not fit. */
size_t lp_packet_end(lp_packet_writer *w);

#endif /* LP_PACKET_H */
