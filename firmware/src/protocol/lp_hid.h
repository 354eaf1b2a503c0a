/* The byte stream over USB HID: 64-byte reports, byte 0 = count (0..63) of valid stream bytes,
 * then the bytes, then zero padding. Reports carry stream bytes, not packets: a packet may span
 * reports and a report may hold the end of one packet and the start of the next. */
#ifndef LP_HID_H
#define LP_HID_H

#include <stddef.h>
#include <stdint.h>

#include "lp_protocol.h"

#define LP_HID_REPORT_SIZE 64
#define LP_HID_MAX_DATA (LP_HID_REPORT_SIZE - 1)

/* Fills report with the next min(len, 63) stream bytes; returns how many it took. */
size_t lp_hid_pack(uint8_t report[LP_HID_REPORT_SIZE], const uint8_t *stream, size_t len);

/* Points *data at the report's stream bytes and sets *count. Returns LP_OK, or LP_ERR_FRAMING
 * when the count byte is over 63: the caller counts a framing error and drops the frame in
 * progress (lp_decoder_reset), since stream bytes were lost. Padding is not checked. */
lp_error lp_hid_unpack(const uint8_t report[LP_HID_REPORT_SIZE], const uint8_t **data, size_t *count);

#endif /* LP_HID_H */
