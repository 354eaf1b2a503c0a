/* Counters the device keeps for STATS (protocol/SPEC.md section 2). The display keeps its own
 * (frames shown, frames replaced in its queue); lp_device.c adds the two when it answers. All
 * counters wrap at 2^32: the host takes differences between two STATS, which stay right across a
 * wrap. */
#ifndef LP_STATS_H
#define LP_STATS_H

#include <stdint.h>

typedef struct {
    uint32_t frames_received;  /* accepted at PRESENT (complete, CRC matched) */
    uint32_t frames_dropped;   /* device side: refused at PRESENT, replaced while partial or held */
    uint32_t crc_errors;       /* BAD_CRC packets */
    uint32_t frame_crc_errors; /* PRESENTs with a bad frame CRC */
    uint32_t framing_errors;   /* FRAMING, OVERSIZE and SHORT packets */
    uint32_t naks_sent;
    uint32_t packets_handled;  /* decoded packets (not in STATS; for tests and debugging) */
    uint32_t tx_short_writes;  /* replies the port did not take whole (not in STATS) */
} lp_stats;

#endif /* LP_STATS_H */
