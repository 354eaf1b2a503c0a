"""The panel's cells as a sparse rectangular matrix, for lighting software that maps LEDs by matrix
position (`latpanel bridge --cells`, issue 16): an xLights custom model and a WLED 2D ledmap.

`cell_grid(layout)` puts every cell, by its centre, into the square of a W x H grid over the panel
it falls in, with the coarsest grid pitch (the fewest matrix positions) at which no two cells share
a square: pitch s from the cells' minimum distance d down, in steps of 1 %, until the cells are
apart; s < d / sqrt(2) always is, since two points in one square of side s are closer than
s * sqrt(2). Row 0 is the top of the panel (as pictures and both tools count rows), column 0 its
left. A cell is its logical index (module * cells + lattice index), the channel order the bridge
serves in cells mode: LED k is channels 3k .. 3k+2.
"""
from __future__ import annotations

import json
import math
from xml.sax.saxutils import quoteattr

from .geometry import centres, to_mm
from .model import Layout

PITCH_STEP = 0.99


def cell_grid(layout: Layout) -> tuple[int, int, list[list[int]]]:
    """(W, H, grid): grid[row][column] is the logical cell whose centre is in that square, or -1."""
    points = [to_mm(layout, p) for p in centres(layout)]
    width_mm, height_mm = layout.panel_mm
    d = layout.min_dist_mm
    s = d
    while True:
        w, h = max(1, math.ceil(width_mm / s)), max(1, math.ceil(height_mm / s))
        grid = [[-1] * w for _ in range(h)]
        clash = False
        for cell, (x, y) in enumerate(points):
            col = min(w - 1, max(0, int(x / s)))
            row = min(h - 1, max(0, int((height_mm - y) / s)))
            if grid[row][col] != -1:
                clash = True
                break
            grid[row][col] = cell
        if not clash:
            return w, h, grid
        s *= PITCH_STEP


def xlights_model(layout: Layout) -> str:
    """An xLights custom model (.xmodel): CustomModel is the grid's rows joined by ";", each row's
    positions by ",", a position holding its node number (logical cell + 1) or nothing; parm1 and
    parm2 are the grid's width and height. Import it in xLights' layout tab (Import Custom Model),
    one node per cell, RGB nodes."""
    w, h, grid = cell_grid(layout)
    rows = ";".join(",".join("" if c < 0 else str(c + 1) for c in row) for row in grid)
    name = f"latpanel {layout.name}"
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<custommodel name={quoteattr(name)} parm1="{w}" parm2="{h}" StringType="RGB Nodes" '
            f'Transparency="0" PixelSize="2" ModelBrightness="" Antialias="1" StrandNames="" NodeNames="" '
            f'CustomModel={quoteattr(rows)} Description={quoteattr(f"layout id {layout.layout_id}")}>\n'
            '</custommodel>\n')


def wled_ledmap(layout: Layout) -> str:
    """A WLED 2D ledmap (ledmap.json): width and height of the matrix, and for each matrix position
    in row-major order the LED there (logical cell), -1 for a gap."""
    w, h, grid = cell_grid(layout)
    flat = [c for row in grid for c in row]
    return json.dumps({"n": f"latpanel {layout.name}", "width": w, "height": h, "map": flat},
                      separators=(",", ":")) + "\n"
