"""The panel cells as latpanel.layout.geometry computed them before the integer rewrite: Fractions
throughout, each edge cell clipped half plane by half plane with lattice.voronoi.clip_halfplane.
Kept verbatim (slow, obviously exact) as the reference the fast version must equal polygon for
polygon, vertex for vertex."""
from __future__ import annotations

from fractions import Fraction
from math import isqrt

from latpanel.lattice.voronoi import clip_halfplane
from latpanel.layout.points import exact_points


def centres(layout):
    lat = layout.lattice
    den, pts = exact_points(lat.n, lat.g, lat.shift)
    d = den // lat.n
    local = [(Fraction(x, d), Fraction(y, d)) for x, y in pts]
    n = layout.cells
    return [(c * n + x, r * n + y) for c, r in layout.order for x, y in local]


def _short_vectors(basis, aspect, bound: int):
    b1, b2 = basis
    k = isqrt(2 * bound // aspect.q(b1)) + 1
    vs = [(a * b1[0] + b * b2[0], a * b1[1] + b * b2[1]) for a in range(-k, k + 1) for b in range(-k, k + 1)]
    return sorted((v for v in vs if v != (0, 0) and aspect.q(v) <= bound), key=aspect.q)


def cells(layout):
    lat = layout.lattice
    aspect, (b1, b2) = lat.aspect, lat.basis
    width, height = layout.grid[0] * lat.n, layout.grid[1] * lat.n
    relevant = [b1, b2, (b2[0] - b1[0], b2[1] - b1[1])]
    relevant += [(-x, -y) for x, y in relevant]
    fundamental = lat.voronoi_cell

    def on_panel(p) -> bool:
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


def _edge_cell(p, panel, on_panel, lat, bound: int):
    aspect = lat.aspect
    while True:
        poly = panel
        for v in _short_vectors(lat.basis, aspect, bound):
            reach2 = max(aspect.q((x - p[0], y - p[1])) for x, y in poly)
            if aspect.q(v) > 4 * reach2:
                return poly
            if on_panel((p[0] + v[0], p[1] + v[1])):
                poly = clip_halfplane(poly, v, aspect, centre=p)
        if 4 * max(aspect.q((x - p[0], y - p[1])) for x, y in poly) <= bound:
            return poly
        bound *= 4
