/* Test patterns (TEST_PATTERN, protocol/SPEC.md): rendered as ordinary RGB888 frames in logical
 * order and submitted to the display like a host frame, so they exercise the whole colour and scan
 * path (a wiring check that bypassed it would prove less). */
#ifndef LP_PATTERNS_H
#define LP_PATTERNS_H

#include <stdbool.h>
#include <stdint.h>

#include "lp_messages.h"

/* LP_OK or LP_ERR_BAD_VALUE (unknown pattern, cell beyond the panel). */
lp_error lp_pattern_check(const lp_msg_test_pattern *p);

/* The lit cell of WALK after elapsed_ms: cell + elapsed / period, wrapping at the panel's end. */
uint32_t lp_pattern_walk_cell(const lp_msg_test_pattern *p, uint32_t elapsed_ms);

/* Renders pattern p into rgb (LP_FRAME_BYTES bytes); walk_cell is WALK's lit cell. OFF renders
 * dark. */
void lp_pattern_render(uint8_t *rgb, const lp_msg_test_pattern *p, uint32_t walk_cell);

/* The colour SCAN_LINES and MODULES give index i (a scan line or a module): eight distinct hues,
 * then the same at a lower level for the next eight, so neighbours always differ. */
void lp_pattern_palette(uint32_t i, uint8_t rgb[3]);

#endif /* LP_PATTERNS_H */
