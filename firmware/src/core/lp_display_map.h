/* The display's view of the layout: scan rows, the shift chain of a row, and where each cell's
 * channel sits on it. Used by lp_display.c, the tests, test patterns and the simulator's virtual
 * board (which turns shifted bits back into cells).
 *
 * Chain addressing: all modules share one shift chain and light the same scan line together;
 * rows = scan lines, a row's chain is LP_MODULE_COUNT * LP_CHAIN_BITS long, and the data input
 * enters the first module in chain order (lp_module_grid[0]): module k's bits follow module
 * k - 1's, so module k owns chain indices k * LP_CHAIN_BITS ... (k + 1) * LP_CHAIN_BITS - 1.
 * Select addressing: one module at a time; rows = modules x scan lines, row address =
 * (module << LP_ADDRESS_BITS) | line, a row's chain is one module's LP_CHAIN_BITS.
 * Within a module's chain, cell column pos and channel slot s (lp_color_order, shift order) sit
 * at pos * LP_CHANNELS_PER_CELL + s. Chain index 0 is nearest the data input (lp_port.h); bit j of
 * a shifted plane (j = 0 shifted first) lands at chain index row_bits - 1 - j. */
#ifndef LP_DISPLAY_MAP_H
#define LP_DISPLAY_MAP_H

#include <stdint.h>

#include "lp_layout.h"

#if LP_MODULE_ADDRESSING_SELECT
#define LP_DISPLAY_ROWS (LP_MODULE_COUNT * LP_SCAN_LINES)
#define LP_DISPLAY_ROW_BITS LP_CHAIN_BITS
#else
#define LP_DISPLAY_ROWS LP_SCAN_LINES
#define LP_DISPLAY_ROW_BITS (LP_MODULE_COUNT * LP_CHAIN_BITS)
#endif
#define LP_DISPLAY_ROW_BYTES ((LP_DISPLAY_ROW_BITS + 7u) / 8u)

/* Plane buffers hold up to this many planes per row (SET_SCAN's max_bit_depth). 12 by default;
 * a board short of RAM may build with less (each buffer is rows x depth x row bytes). */
#ifndef LP_DISPLAY_MAX_DEPTH
#define LP_DISPLAY_MAX_DEPTH 12u
#endif
#define LP_DISPLAY_PLANE_BYTES (LP_DISPLAY_ROWS * LP_DISPLAY_MAX_DEPTH * LP_DISPLAY_ROW_BYTES)

/* Frames are RGB888: a cell has exactly the three channels R, G, B (in any shift order). */
_Static_assert(LP_CHANNELS_PER_CELL == 3u, "the display takes RGB888 frames: 3 channels per cell");
_Static_assert(LP_DISPLAY_MAX_DEPTH >= LP_BIT_DEPTH_DEFAULT && LP_DISPLAY_MAX_DEPTH <= 12u,
               "LP_DISPLAY_MAX_DEPTH must hold the default depth and be at most 12");

/* Row and chain index of channel (0 R, 1 G, 2 B) of a logical cell (< LP_CELLS_TOTAL). */
void lp_display_locate(uint32_t cell, unsigned channel, uint32_t *row, uint32_t *chain_index);

/* The inverse: the cell and channel at a row's chain index. */
void lp_display_cell_at(uint32_t row, uint32_t chain_index, uint32_t *cell, unsigned *channel);

/* The demultiplexer address of a row (what lp_port_set_address gets). */
uint32_t lp_display_row_address(uint32_t row);

#endif /* LP_DISPLAY_MAP_H */
