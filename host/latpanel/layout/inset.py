"""A convex polygon moved inwards edge by edge: each edge's line shifted in by its own distance.

The inset of a convex polygon is the intersection of its edges' half planes, each shifted inwards by
that edge's distance; clipping the polygon by each shifted half plane in turn (Sutherland-Hodgman)
gives exactly that, since each shifted half plane lies inside the original one. Edges whose line
ends up outside the others simply disappear.
"""
from __future__ import annotations

import numpy as np

EPS_MM = 1e-9  # an inset thinner or smaller than this has vanished


def inset(poly: np.ndarray, distances) -> np.ndarray | None:
    """poly (k, 2), counter-clockwise, convex; edge e runs from vertex e to e + 1 and moves in by
    distances[e]. The inset polygon (m, 2) counter-clockwise, or None when nothing is left."""
    pts = [tuple(p) for p in poly.tolist()]
    k = len(pts)
    lines = []
    for e in range(k):
        (x0, y0), (x1, y1) = pts[e], pts[(e + 1) % k]
        dx, dy = x1 - x0, y1 - y0
        length = (dx * dx + dy * dy) ** 0.5
        if length == 0:
            continue  # a repeated vertex bounds nothing
        nx, ny = dy / length, -dx / length  # outward normal of a counter-clockwise edge
        lines.append((nx, ny, nx * x0 + ny * y0 - distances[e]))
    return clip(poly, lines)


def clip(poly: np.ndarray, lines) -> np.ndarray | None:
    """The part of a convex polygon inside every half plane nx x + ny y <= c of lines, or None."""
    out = [tuple(p) for p in poly.tolist()]
    for nx, ny, c in lines:
        out = _clip(out, nx, ny, c)
        if len(out) < 3:
            return None
    result = np.array(out)
    return result if _area(result) > EPS_MM else None


def _clip(pts, nx: float, ny: float, c: float):
    """The part of the polygon with nx x + ny y <= c."""
    out = []
    m = len(pts)
    for i in range(m):
        p, q = pts[i], pts[(i + 1) % m]
        sp, sq = nx * p[0] + ny * p[1] - c, nx * q[0] + ny * q[1] - c
        if sp <= 0:
            out.append(p)
        if (sp < 0 < sq) or (sq < 0 < sp):
            t = sp / (sp - sq)
            out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return out


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def width(poly: np.ndarray) -> float:
    """The convex polygon's smallest width: over its edges, the farthest vertex from the edge's line."""
    best = np.inf
    k = len(poly)
    for e in range(k):
        p, q = poly[e], poly[(e + 1) % k]
        d = q - p
        normal = np.array([d[1], -d[0]]) / np.hypot(*d)
        best = min(best, float(np.max((p - poly) @ normal)))
    return best
