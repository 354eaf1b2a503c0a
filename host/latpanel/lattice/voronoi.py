"""The fundamental Voronoi cell of a 2D lattice and its circumradius (the covering radius).

With a reduced basis b1, b2 (0 <= <b1, b2>), the Voronoi-relevant vectors are +-b1, +-b2 and
+-(b2 - b1); the cell is the intersection of the half planes <p, v> <= |v|^2 / 2, computed exactly
in rationals. Every vertex of the cell is the circumcentre of a Delaunay triangle through the origin,
and all those triangles are congruent to (0, b1, b2), so the covering radius r(n, g) (paper
Definition 1) is the circumradius of that triangle.
"""
from __future__ import annotations

from fractions import Fraction

from .norm import SQUARE, Aspect

Point = tuple[Fraction, Fraction]


def clip_halfplane(poly: list[Point], v, aspect: Aspect = SQUARE, centre=(0, 0)) -> list[Point]:
    """Sutherland-Hodgman, exactly: the part of poly closer to centre than to centre + v (weighted)."""
    wx, wy = aspect.w2 * v[0], aspect.h2 * v[1]
    limit = Fraction(aspect.q(v), 2)

    def side(p: Point) -> Fraction:
        return wx * (p[0] - centre[0]) + wy * (p[1] - centre[1]) - limit

    out: list[Point] = []
    for k, p in enumerate(poly):
        q = poly[(k + 1) % len(poly)]
        sp, sq = side(p), side(q)
        if sp <= 0:
            out.append(p)
        if (sp < 0 < sq) or (sq < 0 < sp):
            t = sp / (sp - sq)
            out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    # drop repeated vertices (a half plane that only touches the polygon)
    return [p for k, p in enumerate(out) if p != out[k - 1]] if len(out) > 1 else out


def voronoi_cell(b1, b2, aspect: Aspect = SQUARE) -> list[Point]:
    """Vertices (counter-clockwise, exact) of the Voronoi cell of 0, in lattice units (x, y)."""
    big = Fraction(4 * (abs(b1[0]) + abs(b1[1]) + abs(b2[0]) + abs(b2[1])) + 4)
    poly: list[Point] = [(-big, -big), (big, -big), (big, big), (-big, big)]
    d = (b2[0] - b1[0], b2[1] - b1[1])
    for v in (b1, b2, d):
        for s in (1, -1):
            poly = clip_halfplane(poly, (s * v[0], s * v[1]), aspect)
    return poly


def covering_radius2(b1, b2, aspect: Aspect = SQUARE) -> Fraction:
    """Exact squared circumradius of the Voronoi cell, weighted units (W^2 x^2 + H^2 y^2)."""
    d = (b2[0] - b1[0], b2[1] - b1[1])
    cross = aspect.w * aspect.h * (b1[0] * b2[1] - b1[1] * b2[0])
    # R = abc / (4 * area) = abc / (2 |cross|)
    return Fraction(aspect.q(b1) * aspect.q(b2) * aspect.q(d), 4 * cross * cross)
