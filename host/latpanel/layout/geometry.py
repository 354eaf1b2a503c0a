"""Exact positions and cells of every LED of a panel.

Geometry is done in lattice units: a module is n x n units (1 unit = W/n mm across, H/n mm up) and
distances use the module's weighted norm W^2 x^2 + H^2 y^2, so the rational arithmetic of the lattice
package applies unchanged and converting to mm is a final scaling.

Cells are the Voronoi cells of the panel's LEDs, clipped to the panel. Modules tile the lattice
seamlessly, so a cell whose six Voronoi-relevant neighbours are all on the panel is exactly the
lattice's fundamental cell translated to its LED, even where it straddles a module border. Along
the panel's edge some neighbours are missing (they would sit on a module that is not there); those
cells are computed from the LEDs that exist and grow to the edge. So the cells partition the panel
exactly: no gaps where a diffuser would leak light, no overlaps.
"""
from __future__ import annotations

from fractions import Fraction
from math import isqrt

from ..lattice.voronoi import clip_halfplane
from .model import Layout
from .points import exact_points

Point = tuple[Fraction, Fraction]


def module_origins(layout: Layout) -> list[tuple[int, int]]:
    """Lower-left corner of each module in chain order, in lattice units."""
    n = layout.cells
    return [(c * n, r * n) for c, r in layout.order]


def centres(layout: Layout) -> list[Point]:
    """Centre of every LED by global logical cell index, in lattice units."""
    lat = layout.lattice
    den, pts = exact_points(lat.n, lat.g, lat.shift)
    d = den // lat.n  # units are 1/n of the module: X/den of the module is X/d units
    local = [(Fraction(x, d), Fraction(y, d)) for x, y in pts]
    return [(ox + x, oy + y) for ox, oy in module_origins(layout) for x, y in local]


def to_mm(layout: Layout, p: Point) -> tuple[float, float]:
    w, h = layout.size_mm
    n = layout.cells
    return float(p[0] * Fraction(w) / n), float(p[1] * Fraction(h) / n)


def polygon_area(poly: list[Point]) -> Fraction:
    """Signed area (positive for counter-clockwise) by the shoelace formula, exactly."""
    twice = sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(poly, poly[1:] + poly[:1]))
    return twice / 2


def _short_vectors(basis, aspect, bound: int) -> list[tuple[int, int]]:
    """Nonzero lattice vectors with weighted q(v) <= bound, shortest first.

    For a reduced basis |a*b1 + b*b2|^2 >= (a^2 |b1|^2 + b^2 |b2|^2) / 2, so |a|, |b| <= k suffice.
    """
    b1, b2 = basis
    k = isqrt(2 * bound // aspect.q(b1)) + 1
    vs = [(a * b1[0] + b * b2[0], a * b1[1] + b * b2[1]) for a in range(-k, k + 1) for b in range(-k, k + 1)]
    return sorted((v for v in vs if v != (0, 0) and aspect.q(v) <= bound), key=aspect.q)


def cells(layout: Layout) -> list[list[Point]]:
    """Counter-clockwise polygon of every LED's cell by global index, in lattice units."""
    lat = layout.lattice
    aspect, (b1, b2) = lat.aspect, lat.basis
    width, height = layout.grid[0] * lat.n, layout.grid[1] * lat.n
    relevant = [b1, b2, (b2[0] - b1[0], b2[1] - b1[1])]
    relevant += [(-x, -y) for x, y in relevant]
    fundamental = lat.voronoi_cell

    def on_panel(p: Point) -> bool:
        return 0 <= p[0] < width and 0 <= p[1] < height

    panel = [(Fraction(0), Fraction(0)), (Fraction(width), Fraction(0)),
             (Fraction(width), Fraction(height)), (Fraction(0), Fraction(height))]
    polys = []
    for p in centres(layout):
        if all(on_panel((p[0] + v[0], p[1] + v[1])) for v in relevant):
            polys.append([(p[0] + x, p[1] + y) for x, y in fundamental])
        else:
            polys.append(_edge_cell(p, panel, on_panel, lat, 4 * max(aspect.q(v) for v in relevant)))
    return polys


def _edge_cell(p: Point, panel, on_panel, lat, bound: int) -> list[Point]:
    """Voronoi cell of an LED near the panel edge among the LEDs that exist, clipped to the panel."""
    aspect = lat.aspect
    while True:
        poly = panel
        for v in _short_vectors(lat.basis, aspect, bound):
            reach2 = max(aspect.q((x - p[0], y - p[1])) for x, y in poly)
            if aspect.q(v) > 4 * reach2:
                return poly  # every farther LED's bisector misses the cell: it is final
            if on_panel((p[0] + v[0], p[1] + v[1])):
                poly = clip_halfplane(poly, v, aspect, centre=p)
        if 4 * max(aspect.q((x - p[0], y - p[1])) for x, y in poly) <= bound:
            return poly  # every vector that could still cut was tried
        bound *= 4  # the cell reaches farther than the vectors tried: try longer ones
