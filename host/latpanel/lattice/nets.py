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
    rows. In base-b digits t = t1*b + t0, a = a1*b + a0 that row is (t1 + v*a1 + (t0 + v*a0) // b)
    mod b, and adding t1 only permutes the rows: whether column u fits depends on t0 = t mod b =
    c mod b alone, the same for every column. So an offset is good when `fits[c mod b]`, decided once
    per t0: O(b^2) per generator.
    """
    return _fits(b, a)[np.arange(b * b) % b]


def _fits(b: int, a: int) -> np.ndarray:
    """fits[t0] for t0 in [0, b) (see net_offsets); all False when gcd(a, b^2) != 1."""
    n = b * b
    if gcd(a, n) != 1:
        return np.zeros(b, dtype=bool)
    a1, a0 = divmod(a % n, b)
    t0 = np.arange(b, dtype=np.int64)[:, None]
    v = np.arange(b, dtype=np.int64)[None, :]
    rows = (v * a1 + (t0 + v * a0) // b) % b  # (t0, v), up to the shift by t1
    hits = np.bincount((t0 * b + rows).ravel(), minlength=b * b).reshape(b, b)
    return (hits == 1).all(axis=1)


def net_shifts(b: int, a: int) -> list[tuple[int, int]]:
    """The integer shifts s in [0, b)^2, in the order s2 then s1, that make L(b^2, (1, a)) + s/n a
    (0, 2, 2)-net."""
    fits = _fits(b, a)
    if not fits.any():
        return []
    s1, s2 = np.meshgrid(np.arange(b), np.arange(b))  # row-major: s2 outer, s1 inner
    ok = fits[(s2 - s1 * a) % b]  # the offset s2 - s1*a, mod n, then mod b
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

    progress(done, total) counts the n minimum distances, then the coprime candidates tried; the
    search usually stops long before the last candidate, and then reports total.
    """
    if b < 2:
        raise ValueError(f"base b = {b} must be at least 2")
    n = b * b
    a = np.arange(1, n, dtype=np.int64)
    a = a[np.gcd(a, n) == 1]
    total = n + len(a)
    d2 = korobov_min_dist2(n, SQUARE, progress=(lambda done, _: progress(done, total)) if progress else None)
    candidates = a[np.lexsort((a, -d2[a].astype(np.int64)))].tolist()
    try:
        for k, c in enumerate(candidates):
            if progress and k % 16 == 0:
                progress(n + k, total)
            shifts = net_shifts(b, c)
            if shifts:
                assert is_net(*shifted_points(n, (1, c), shifts[0]), n, b, 2), (b, c, shifts[0])
                return NetResult(b, n, c, shifts[0], int(d2[c]))
        return None
    finally:
        if progress:
            progress(total, total)
