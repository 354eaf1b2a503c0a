#include "lp_color.h"

uint16_t lp_color_cie(uint8_t v)
{
    /* With L* = 100 v / 255 kept as the exact fraction: L* > 8 <=> 100 v > 2040, and
     * (L* + 16) / 116 = (100 v + 4080) / 29580, so Y * 65535 is one integer division of values
     * below 2^61 (29580^3 * 65535 < 1.7e18): exact rounding, no floating point anywhere. */
    if (100u * v > 2040u) {
        const uint64_t t = 100u * (uint64_t)v + 4080u;
        const uint64_t den = 29580ull * 29580ull * 29580ull;
        return (uint16_t)((t * t * t * 65535u + den / 2u) / den);
    }
    /* Linear toe: Y = L* / kappa with kappa = 24389 / 27 (the exact CIE constant). */
    const uint64_t num = 65535ull * 100u * 27u * v;
    const uint64_t den = 255ull * 24389u;
    return (uint16_t)((num + den / 2u) / den);
}

uint32_t lp_color_brightness_duty(uint8_t brightness)
{
    /* Rounded so that 255 gives the full slot exactly (no "full" brightness that is 99.6 %). */
    return ((uint32_t)brightness * LP_DUTY_FULL + 127u) / 255u;
}

uint64_t lp_color_estimate_ua(const uint64_t *sums, const uint16_t *ma, unsigned channels, uint32_t full_scale,
                              uint32_t rows)
{
    uint64_t num = 0;
    for (unsigned c = 0; c < channels; c++) {
        num += sums[c] * ma[c];
    }
    /* uA = sum(level / full_scale * mA) * 1000 / rows; numerator < 2^63 for any layout the header
     * types allow (levels < 2^16, cells < 2^32 / 3, mA <= 1000 by the schema). */
    const uint64_t den = (uint64_t)full_scale * rows;
    return (num * 1000u + den - 1u) / den;
}

uint32_t lp_color_power_cap(uint64_t estimate_ua, uint32_t budget_ma)
{
    const uint64_t budget_ua = (uint64_t)budget_ma * 1000u;
    if (estimate_ua <= budget_ua) {
        return LP_DUTY_FULL;
    }
    /* Floor: estimate * cap / 2^16 <= budget holds exactly. */
    return (uint32_t)((budget_ua << 16) / estimate_ua);
}
