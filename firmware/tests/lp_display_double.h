/* A test double of lp_display.h for the device tests: records every call, so a test can check
 * exactly what the protocol side handed the display. Linked only into lp_test_device (the real
 * display is tested on its own and end to end in lp_test_device_e2e). */
#ifndef LP_DISPLAY_DOUBLE_H
#define LP_DISPLAY_DOUBLE_H

#include <stdbool.h>
#include <stdint.h>

#include "lp_display.h"
#include "lp_layout.h"

typedef struct {
    unsigned inits;
    unsigned submits;
    uint8_t last[LP_CELLS_TOTAL * 3u]; /* the last submitted frame */
    uint16_t last_id;
    uint32_t last_crc;
    bool pending;      /* submitted, not yet at a refresh boundary (lp_double_refresh) */
    bool dark;         /* lp_display_blank */
    unsigned blanks;   /* lp_display_blank calls */
    uint8_t brightness;
    unsigned lut_calls, lut_resets;
    uint8_t lut_channel, lut_first;
    uint16_t lut_values[256];
    size_t lut_count;
    uint32_t power_ma;
    uint8_t scan_depth;
    bool scan_dither;
    uint16_t scan_lsb, scan_blank;
    bool reject;       /* setters return false (the display refusing a value) */
    unsigned polls, scan_steps;
    lp_display_status status;
} lp_display_double;

extern lp_display_double lp_dd;

/* A refresh boundary: the pending frame reaches the LEDs (frames_shown + 1). */
void lp_double_refresh(void);

#endif
