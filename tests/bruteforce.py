"""Independent brute force for the lattice tests: distances straight from the point sets.

Nothing here uses bases or reduction: points are generated as i*g mod n and distances are taken on
the torus, min(|dx|, n - |dx|) per axis, under the weighted norm W^2 dx^2 + H^2 dy^2. Modules tile,
so a point's distance to its own copy one period away (W^2 n^2 or H^2 n^2) counts too; it is the
minimum only for tiny n.
"""
from __future__ import annotations

import numpy as np


def torus_d2(dx, dy, n: int, w: int, h: int):
    dx, dy = np.abs(dx) % n, np.abs(dy) % n
    dx, dy = np.minimum(dx, n - dx), np.minimum(dy, n - dy)
    return w * w * dx * dx + h * h * dy * dy


def korobov_all_pairs(n: int, w: int = 1, h: int = 1) -> np.ndarray:
    """min over all point pairs i != j of L(n, (1, a)), for every a = 0..n-1 (index a)."""
    i, j = np.triu_indices(n, 1)  # every unordered pair of distinct points
    period = min(w * w, h * h) * n * n
    out = np.empty(n, dtype=np.int64)
    for a in range(n):
        y = (a * np.arange(n, dtype=np.int64)) % n
        pairs = torus_d2(i - j, y[i] - y[j], n, w, h)
        out[a] = min(period, int(pairs.min())) if len(pairs) else period
    return out


def general_through_origin(n: int, w: int = 1, h: int = 1) -> np.ndarray:
    """(n, n) array: min distance of L(n, (g1, g2)) for every generator; -1 where it gives < n points.

    The point set is a group, so the minimum over all pairs equals the minimum over pairs with the
    origin: point k*g for k = 1..n-1 (a repeated point, distance 0, marks a degenerate generator).
    """
    k = np.arange(1, n, dtype=np.int64)
    out = np.empty((n, n), dtype=np.int64)
    for g1 in range(n):
        g2 = np.arange(n, dtype=np.int64)[:, None]
        d2 = torus_d2((g1 * k)[None, :], g2 * k[None, :], n, w, h)
        best = np.minimum(d2.min(axis=1), min(w * w, h * h) * n * n)
        out[g1] = np.where(best == 0, -1, best)
    return out
