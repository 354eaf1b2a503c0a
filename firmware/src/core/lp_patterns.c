#include "lp_patterns.h"

#include <assert.h>
#include <string.h>

#include "lp_frames.h"
#include "lp_layout.h"

lp_error lp_pattern_check(const lp_msg_test_pattern *p)
{
    if (p->pattern > LP_PATTERN_INDEX_GRADIENT || p->cell >= LP_CELLS_TOTAL) {
        return LP_ERR_BAD_VALUE;
    }
    return LP_OK;
}

uint32_t lp_pattern_walk_cell(const lp_msg_test_pattern *p, uint32_t elapsed_ms)
{
    assert(p->cell < LP_CELLS_TOTAL);
    if (p->period_ms == 0) {
        return p->cell;
    }
    uint32_t steps = (elapsed_ms / p->period_ms) % LP_CELLS_TOTAL;
    return (uint32_t)(((uint64_t)p->cell + steps) % LP_CELLS_TOTAL);
}

void lp_pattern_palette(uint32_t i, uint8_t rgb[3])
{
    static const uint8_t hues[8][3] = {
        {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}, {0, 1, 1}, {1, 0, 1}, {1, 1, 1}, {1, 0, 0},
    };
    /* The eighth hue is orange (red plus half green) rather than a repeat of red. */
    static const uint8_t levels[4] = {255, 96, 160, 48};
    const uint8_t *h = hues[i % 8u];
    uint8_t level = levels[(i / 8u) % 4u];
    rgb[0] = (uint8_t)(h[0] * level);
    rgb[1] = (uint8_t)(i % 8u == 7u ? level / 2u : h[1] * level);
    rgb[2] = (uint8_t)(h[2] * level);
}

static void put(uint8_t *rgb, uint32_t cell, const uint8_t c[3])
{
    memcpy(rgb + (size_t)cell * LP_FRAME_CHANNELS, c, 3);
}

void lp_pattern_render(uint8_t *rgb, const lp_msg_test_pattern *p, uint32_t walk_cell)
{
    assert(rgb != NULL && lp_pattern_check(p) == LP_OK);
    const uint8_t colour[3] = {p->r, p->g, p->b};
    uint8_t c[3];
    if (p->pattern == LP_PATTERN_OFF || p->pattern == LP_PATTERN_WALK) {
        memset(rgb, 0, LP_FRAME_BYTES);
        if (p->pattern == LP_PATTERN_WALK) {
            assert(walk_cell < LP_CELLS_TOTAL);
            put(rgb, walk_cell, colour);
        }
        return;
    }
    for (uint32_t i = 0; i < LP_CELLS_TOTAL; i++) {
        uint32_t module = i / LP_CELLS_PER_MODULE, k = i % LP_CELLS_PER_MODULE;
        switch (p->pattern) {
        case LP_PATTERN_SOLID: memcpy(c, colour, 3); break;
        case LP_PATTERN_SCAN_LINES: lp_pattern_palette(lp_demux_line[k], c); break;
        case LP_PATTERN_MODULES: lp_pattern_palette(module, c); break;
        case LP_PATTERN_INDEX_GRADIENT: {
            /* Ramps from 0 at cell 0 to the colour (white when none is given) at the last cell. */
            uint32_t level = LP_CELLS_TOTAL > 1u ? i * 255u / (LP_CELLS_TOTAL - 1u) : 255u;
            bool white = p->r == 0 && p->g == 0 && p->b == 0;
            for (int ch = 0; ch < 3; ch++) {
                c[ch] = (uint8_t)((white ? 255u : colour[ch]) * level / 255u);
            }
            break;
        }
        default: assert(0 && "checked pattern"); break;
        }
        put(rgb, i, c);
    }
}
