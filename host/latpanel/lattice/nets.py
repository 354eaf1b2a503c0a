"""(t, m, 2)-nets and the shifted Korobov lattices that are (0, 2, 2)-nets (paper section 2.1).

Points are given exactly as integer numerators over a common denominator n. A point set is a
(t, m, 2)-net in base b when every elementary interval of volume b^(t-m),
[i/b^d1, (i+1)/b^d1) x [j/b^d2, (j+1)/b^d2) with d1 + d2 = m - t, holds exactly b^t points.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import gcd
from typing import Optional

import numpy as np

from .search import korobov_min_dist2
from .norm import SQUARE


def is_net(xs, ys, den: int, b: int, m: int, t: int = 0) -> bool:
    """Exact (t, m, 2)-net test for the points (xs[k]/den, ys[k]/den) in [0, 1)^2."""
    if t < 0 or t > m:
        raise ValueError(f"t = {t} must lie in [0, m = {m}]")
    # int64 is exact while den * b^m fits; otherwise Python ints
    dtype = np.int64 if den * b**m < 2**62 else object
    xs, ys = np.asarray(xs).astype(dtype), np.asarray(ys).astype(dtype)
    if len(xs) != b**m or len(ys) != len(xs):
        return False
    if (xs < 0).any() or (ys < 0).any() or (xs >= den).any() or (ys >= den).any():
        return False
    for d1 in range(m - t + 1):
        d2 = m - t - d1
        # box index floor(x * b^d1), floor(y * b^d2): integer division, no rounding
        box = (xs * b**d1 // den) * b**d2 + ys * b**d2 // den
        counts = np.bincount(box.astype(np.int64), minlength=b ** (m - t))
        if not (counts == b**t).all():
            return False
    return True


def shifted_points(n: int, g, shift) -> tuple[np.ndarray, np.ndarray]:
    """Numerators over n of (i*g + s) mod n for an integer shift s = n*Delta."""
    i = np.arange(n, dtype=np.int64)
    return (i * g[0] + shift[0]) % n, (i * g[1] + shift[1]) % n


def net_offsets(b: int, a: int) -> np.ndarray:
    """Which offsets c in [0, n) make {(j, (j*a + c) mod n)} a (0, 2, 2)-net in base b (n = b^2).

    A shift (s1, s2) gives the same point set as the offset c = s2 - s1*a (reindex j = i + s1), so
    nets are decided per offset. With gcd(a, n) = 1 the one-dimensional intervals (width 1/n) hold one
    point each whatever the offset, so only the b x b boxes remain: column u holds the points
    j = u*b + v, v < b, whose rows ((t + v*a) mod n) // b, with t = (u*b*a + c) mod n, must be all b
    rows. `fits[t]` decides that once per t; an offset is good when every column's t fits. O(b^3).
    """
    n = b * b
    if gcd(a, n) != 1:
        return np.zeros(n, dtype=bool)
    t = np.arange(n, dtype=np.int64)
    v = np.arange(b, dtype=np.int64)
    rows = ((t[:, None] + v[None, :] * a) % n) // b  # (t, v)
    hits = np.bincount((t[:, None] * b + rows).ravel(), minlength=n * b).reshape(n, b)
    fits = (hits == 1).all(axis=1)
    u = np.arange(b, dtype=np.int64)
    return fits[(u[:, None] * b * a + t[None, :]) % n].all(axis=0)


def net_shifts(b: int, a: int) -> list[tuple[int, int]]:
    """The integer shifts s in [0, b)^2, in the order s2 then s1, that make L(b^2, (1, a)) + s/n a
    (0, 2, 2)-net."""
    n = b * b
    good = net_offsets(b, a)
    s1, s2 = np.meshgrid(np.arange(b), np.arange(b))  # row-major: s2 outer, s1 inner
    ok = good[(s2 - s1 * a) % n]
    return [(int(x), int(y)) for x, y in zip(s1[ok], s2[ok])]


@dataclass(frozen=True)
class NetResult:
    b: int
    n: int
    a: int
    shift: tuple[int, int]  # n * Delta
    min_dist2: int


def net_search(b: int, progress=None) -> Optional[NetResult]:
    """The max-min-distance Korobov lattice with n = b^2 that a shift makes a (0, 2, 2)-net.

    Candidates are tried in order of decreasing minimum distance (smallest a first among ties); the
    first with a valid shift wins, with the first valid shift in the order s2, then s1. The winner is
    confirmed by the general checker is_net.
    """
    if b < 2:
        raise ValueError(f"base b = {b} must be at least 2")
    n = b * b
    d2 = korobov_min_dist2(n, SQUARE)
    candidates = sorted((a for a in range(1, n) if gcd(a, n) == 1), key=lambda a: (-int(d2[a]), a))
    for k, a in enumerate(candidates):
        if progress:
            progress(k, len(candidates))
        shifts = net_shifts(b, a)
        if shifts:
            assert is_net(*shifted_points(n, (1, a), shifts[0]), n, b, 2), (b, a, shifts[0])
            return NetResult(b, n, a, shifts[0], int(d2[a]))
    return None
