/* Colour pipeline helpers of the display: the default CIE 1931 lightness table, the brightness
 * duty and the power limiter's estimate. Layout-independent (sizes come in as arguments) and
 * integer-only, so they are unit-testable on the host and cheap on a Cortex-M4 without touching
 * the FPU. Duties are Q16: 65536 = the whole slot lit. */
#ifndef LP_COLOR_H
#define LP_COLOR_H

#include <stdint.h>

#define LP_DUTY_FULL 65536u

/* CIE 1931 lightness of input v / 255 as a 16-bit output level (full scale 65535), computed with
 * integers only: L* = 100 v / 255; Y = ((L* + 16) / 116)^3 above L* = 8, else L* * 27 / 24389. */
uint16_t lp_color_cie(uint8_t v);

/* Brightness 0 ... 255 as a duty: 255 -> LP_DUTY_FULL exactly, 0 -> 0. */
uint32_t lp_color_brightness_duty(uint8_t brightness);

/* The average current in uA a frame draws at full duty, rounded up (the limiter must not
 * under-estimate). sums[c]: the sum over all cells of channel c's LUT output (16-bit levels);
 * ma[c]: that channel's LED current at full scale; full_scale: the level that lights a whole
 * slot (((2^depth - 1) << (16 - depth)), so the top displayed code counts as 100 %); rows: the
 * multiplexing ratio (each cell is lit 1/rows of the time). */
uint64_t lp_color_estimate_ua(const uint64_t *sums, const uint16_t *ma, unsigned channels, uint32_t full_scale,
                              uint32_t rows);

/* The largest duty (<= LP_DUTY_FULL) that keeps estimate_ua * duty / LP_DUTY_FULL within budget_ma. */
uint32_t lp_color_power_cap(uint64_t estimate_ua, uint32_t budget_ma);

#endif /* LP_COLOR_H */
