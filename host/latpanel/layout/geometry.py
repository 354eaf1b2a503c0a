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

Everything is exact integer arithmetic. Centres are integer numerators over one denominator d. An
edge cell is clipped in coordinates local to its LED and scaled by d, where the panel's sides and
every bisector are lines a x + b y <= c with small integer coefficients; the polygon is kept as the
cyclic list of the lines its edges lie on, and each vertex is the intersection of two of those lines
(homogeneous integers, reduced), so numbers never grow with the number of clips. cells() gives
Fractions; cell_vertices() the same vertices as correctly rounded floats, without making Fractions.
"""
from __future__ import annotations

from fractions import Fraction
from math import gcd, isqrt, lcm

import numpy as np

from .model import Layout
from .points import exact_points

Point = tuple[Fraction, Fraction]
Line = tuple[int, int, int]  # a x + b y <= c
Vertex = tuple[int, int, int]  # (X, Y, Z): the point (X / Z, Y / Z), Z > 0, gcd 1

_EXACT_FLOAT = 2 ** 53  # integers below this are exact doubles, so one division rounds correctly


def module_origins(layout: Layout) -> list[tuple[int, int]]:
    """Lower-left corner of each module in chain order, in lattice units."""
    n = layout.cells
    return [(c * n, r * n) for c, r in layout.order]


def centre_numerators(layout: Layout) -> tuple[int, list[tuple[int, int]]]:
    """(d, [(X, Y)]): the centre of LED k is (X / d, Y / d) in lattice units, by global index."""
    lat = layout.lattice
    den, pts = exact_points(lat.n, lat.g, lat.shift)
    d = den // lat.n  # units are 1/n of the module: X/den of the module is X/d units
    return d, [(ox * d + x, oy * d + y) for ox, oy in module_origins(layout) for x, y in pts]


def centres(layout: Layout) -> list[Point]:
    """Centre of every LED by global logical cell index, in lattice units."""
    d, nums = centre_numerators(layout)
    return [(Fraction(x, d), Fraction(y, d)) for x, y in nums]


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


class _Cells:
    """The cells of one layout as exact integers: interior cells by their centre, edge cells as
    vertex lists (homogeneous, local to their centre, scaled by d)."""

    def __init__(self, layout: Layout):
        lat = layout.lattice
        self.aspect, (b1, b2) = lat.aspect, lat.basis
        self.basis = lat.basis
        self.d, self.nums = centre_numerators(layout)
        d = self.d
        self.width_d, self.height_d = layout.grid[0] * lat.n * d, layout.grid[1] * lat.n * d
        relevant = [b1, b2, (b2[0] - b1[0], b2[1] - b1[1])]
        relevant += [(-x, -y) for x, y in relevant]
        fundamental = lat.voronoi_cell
        self.fden = lcm(*(c.denominator for v in fundamental for c in v))
        self.fnum = [(x.numerator * (self.fden // x.denominator), y.numerator * (self.fden // y.denominator))
                     for x, y in fundamental]
        interior = self._interior(relevant)
        self._vectors: dict[int, list[tuple[int, int]]] = {}
        bound = 4 * max(self.aspect.q(v) for v in relevant)
        self.edge = {k: self._edge_cell(self.nums[k], bound) for k in np.flatnonzero(~interior).tolist()}

    def _interior(self, relevant) -> np.ndarray:
        """Whether each LED has all six Voronoi-relevant neighbours on the panel."""
        d = self.d
        nums = np.array(self.nums, dtype=object if max(self.width_d, self.height_d) > 2 ** 60 else np.int64)
        ok = np.ones(len(nums), bool)
        for vx, vy in relevant:
            x, y = nums[:, 0] + vx * d, nums[:, 1] + vy * d
            ok &= (x >= 0) & (x < self.width_d) & (y >= 0) & (y < self.height_d)
        return ok

    def _short(self, bound: int) -> list[tuple[int, int]]:
        if bound not in self._vectors:
            self._vectors[bound] = _short_vectors(self.basis, self.aspect, bound)
        return self._vectors[bound]

    def _edge_cell(self, centre: tuple[int, int], bound: int) -> list[Vertex]:
        """Voronoi cell of an LED near the panel edge among the LEDs that exist, clipped to the panel;
        local vertices (X, Y, Z) meaning centre + (X, Y) / (d Z)."""
        px, py = centre
        d, w2, h2 = self.d, self.aspect.w2, self.aspect.h2
        right, top = self.width_d - px, self.height_d - py
        # the panel counter-clockwise from its lower-left corner; each vertex with the line its
        # outgoing edge lies on
        panel = [((-px, -py, 1), (0, -1, py)), ((right, -py, 1), (1, 0, right)),
                 ((right, top, 1), (0, 1, top)), ((-px, top, 1), (-1, 0, px))]
        d2 = d * d
        while True:
            poly = panel
            reach = _reach(poly, w2, h2)  # (N, D): max weighted |vertex|^2 = N / D, local units
            for vx, vy in self._short(bound):
                q = w2 * vx * vx + h2 * vy * vy
                if q * d2 * reach[1] > 4 * reach[0]:
                    return [v for v, _ in poly]  # every farther LED's bisector misses the cell: final
                x, y = px + vx * d, py + vy * d
                if 0 <= x < self.width_d and 0 <= y < self.height_d:
                    clipped = _clip(poly, (2 * w2 * vx, 2 * h2 * vy, d * q))
                    if clipped is not poly:
                        poly, reach = clipped, _reach(clipped, w2, h2)
            if 4 * reach[0] <= bound * d2 * reach[1]:
                return [v for v, _ in poly]  # every vector that could still cut was tried
            bound *= 4  # the cell reaches farther than the vectors tried: try longer ones

    def fractions(self) -> list[list[Point]]:
        d, out = self.d, []
        den = d * self.fden
        for k, (px, py) in enumerate(self.nums):
            if k in self.edge:
                out.append([(Fraction(px * z + x, d * z), Fraction(py * z + y, d * z)) for x, y, z in self.edge[k]])
            else:
                cx, cy = px * self.fden, py * self.fden
                out.append([(Fraction(cx + fx * d, den), Fraction(cy + fy * d, den)) for fx, fy in self.fnum])
        return out

    def floats(self) -> tuple[np.ndarray, np.ndarray]:
        counts = np.full(len(self.nums), len(self.fnum), np.int64)
        for k, poly in self.edge.items():
            counts[k] = len(poly)
        start = np.concatenate([[0], np.cumsum(counts)])
        xy = np.empty((int(start[-1]), 2))
        interior = np.ones(len(self.nums), bool)
        interior[list(self.edge)] = False
        d, den = self.d, self.d * self.fden
        big = (max(self.width_d, self.height_d) * self.fden + max(abs(c) for v in self.fnum for c in v) * d
               >= _EXACT_FLOAT or den >= _EXACT_FLOAT)
        if interior.any():
            idx = np.flatnonzero(interior)
            rows = start[idx][:, None] + np.arange(len(self.fnum))[None, :]
            if big:  # Python ints: slower, still one correct rounding
                vals = [[((self.nums[k][0] * self.fden + fx * d) / den, (self.nums[k][1] * self.fden + fy * d) / den)
                         for fx, fy in self.fnum] for k in idx.tolist()]
                xy[rows] = np.array(vals, float)
            else:  # every numerator and the denominator are exact doubles: IEEE division rounds once
                c = np.array(self.nums, np.int64)[idx] * self.fden
                f = np.array(self.fnum, np.int64) * d
                xy[rows, 0] = (c[:, 0:1] + f[None, :, 0]).astype(float) / float(den)
                xy[rows, 1] = (c[:, 1:2] + f[None, :, 1]).astype(float) / float(den)
        for k, poly in self.edge.items():
            px, py = self.nums[k]
            xy[start[k]:start[k + 1]] = [((px * z + x) / (d * z), (py * z + y) / (d * z)) for x, y, z in poly]
        return xy, start


def _reach(poly, w2: int, h2: int) -> tuple[int, int]:
    """max over vertices of (w2 X^2 + h2 Y^2) / Z^2, as (numerator, denominator)."""
    best_n, best_d = 0, 1
    for (x, y, z), _ in poly:
        n, dz = w2 * x * x + h2 * y * y, z * z
        if n * best_d > best_n * dz:
            best_n, best_d = n, dz
    return best_n, best_d


def _meet(l1: Line, l2: Line) -> Vertex:
    """The point on both lines (not parallel), reduced, Z > 0."""
    a1, b1, c1 = l1
    a2, b2, c2 = l2
    x, y, z = c1 * b2 - c2 * b1, a1 * c2 - a2 * c1, a1 * b2 - a2 * b1
    if z < 0:
        x, y, z = -x, -y, -z
    g = gcd(x, y, z)
    return (x // g, y // g, z // g)


def _clip(poly, line: Line):
    """Sutherland-Hodgman by the half plane a x + b y <= c, exactly (the same vertices, in the same
    order, as lattice.voronoi.clip_halfplane); poly itself when no vertex is outside."""
    a, b, c = line
    sides = [a * x + b * y - c * z for (x, y, z), _ in poly]  # sign = side, as Z > 0
    if all(s <= 0 for s in sides):
        return poly
    out: list = []
    m = len(poly)
    for k in range(m):
        p, edge = poly[k]
        sp, sq = sides[k], sides[(k + 1) % m]
        if sp <= 0:
            # an edge that leaves the half plane at p runs on along the clip line
            out.append((p, line if sp == 0 and sq > 0 else edge))
        if sp < 0 < sq:
            out.append((_meet(edge, line), line))
        elif sq < 0 < sp:
            out.append((_meet(edge, line), edge))
    if len(out) <= 1:
        return out
    # drop repeated vertices (a half plane that only touches the polygon); the kept vertex's edge
    # is the one the last of its copies leaves on
    kept = [k for k in range(len(out)) if out[k][0] != out[k - 1][0]]
    return [(out[k][0], out[(kept[(i + 1) % len(kept)] - 1) % len(out)][1]) for i, k in enumerate(kept)]


def cells(layout: Layout) -> list[list[Point]]:
    """Counter-clockwise polygon of every LED's cell by global index, in lattice units."""
    return _Cells(layout).fractions()


def cell_vertices(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """(xy, start): the vertices of cells(layout) as floats (each the correctly rounded value of the
    exact one), cell k being xy[start[k]:start[k + 1]]; fast, for drawing and resampling."""
    return _Cells(layout).floats()
