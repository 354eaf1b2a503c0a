"""`latpanel lattice show`: the picture of the paper's Fig. 5 for any lattice.

Points, their Voronoi cells (periodic, so cells wrap across the border), the reduced basis drawn
from the point nearest the centre, and the circumcircle of radius r(n, g) around it.
"""
from __future__ import annotations

import numpy as np

from ..canvas import Canvas
from .rank1 import Rank1Lattice

CELL_FILL = (228, 236, 247)
CELL_EDGE = (90, 110, 140)
POINT = (20, 20, 20)
BASIS = ((200, 40, 40), (30, 140, 60))
CIRCLE = (230, 140, 0)
FUNDAMENTAL = (255, 236, 200)


def draw_lattice(lat: Rank1Lattice, path, height_px: int = 800) -> None:
    w = lat.aspect.w / lat.aspect.h  # unit height
    margin = 40
    scale = (height_px - 2 * margin)
    canvas = Canvas(0.0, 0.0, w, 1.0, scale, margin_px=margin, background=(250, 250, 250))
    pts = lat.points() * np.array([w, 1.0])
    cell = np.array([(float(x) / lat.n * w, float(y) / lat.n) for x, y in lat.voronoi_cell])
    shown = [(p + (dx * w, dy)) for p in pts for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    reach = np.abs(cell).max(axis=0)
    shown = [p for p in shown if -reach[0] <= p[0] <= w + reach[0] and -reach[1] <= p[1] <= 1 + reach[1]]
    for p in shown:
        canvas.polygon(cell + p, fill=CELL_FILL, outline=CELL_EDGE)
    # clip everything outside the unit rectangle back to the background
    img = canvas.image
    img[:margin], img[-margin:], img[:, :margin], img[:, -margin:] = 250, 250, 250, 250
    canvas.polygon([(0, 0), (w, 0), (w, 1), (0, 1)], outline=(0, 0, 0), width=2)
    canvas.dots(pts, max(1.5, min(5.0, 0.12 * lat.min_dist * scale)), POINT)
    centre = pts[np.argmin(((pts - (w / 2, 0.5)) ** 2).sum(axis=1))]
    canvas.polygon(cell + centre, fill=FUNDAMENTAL, outline=CELL_EDGE)
    canvas.dots([centre], max(1.5, min(5.0, 0.12 * lat.min_dist * scale)), POINT)
    for b, color in zip(lat.basis, BASIS):
        canvas.arrow(centre, centre + (b[0] / lat.n * w, b[1] / lat.n), color, 2)
    canvas.circle(centre, lat.covering_radius, CIRCLE, 2)
    title = f"L({lat.n}, ({lat.g[0]}, {lat.g[1]}))  aspect {lat.aspect}  " \
            f"d_min {lat.min_dist:.4f}  r {lat.covering_radius:.4f}  hex {lat.hex_ratio:.4f}"
    canvas.text_px(title, margin, margin - 14, 0.5, (0, 0, 0))
    canvas.save(path)
