"""Maximized-minimum-distance search over rank-1 lattices with n points.

Families (paper section 2.2):
- korobov: g = (1, a), a = 1..n-1;
- coprime: korobov with gcd(n, a) = 1 (a Latin hypercube: one point per row and column);
- general: every rank-1 lattice with n distinct points. Two generators giving the same point set are
  the same lattice, so the family is enumerated by Hermite normal form: bases (d, y0), (0, n/d) with
  d | n, 0 <= y0 < n/d and gcd(d, n/d, y0) = 1 (exactly the cyclic ones). That is
  n * prod_{p | n} (1 + 1/p) lattices instead of n^2 generators.
Ties go to the smallest a (Korobov form first), then to the lexicographically smallest generator.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import gcd
from typing import Callable, Optional

import numpy as np

from .batch import reduce_min_q
from .norm import SQUARE, Aspect

FAMILIES = ("korobov", "coprime", "general")

Progress = Optional[Callable[[int, int], None]]


@dataclass(frozen=True)
class SearchResult:
    n: int
    family: str
    aspect: Aspect
    g: tuple[int, int]
    min_dist2: int
    candidates: int  # how many distinct lattices were compared

    @property
    def a(self) -> Optional[int]:
        return self.g[1] if self.g[0] == 1 else None


def korobov_min_dist2(n: int, aspect: Aspect = SQUARE, a_values=None, progress: Progress = None) -> np.ndarray:
    """min_dist2 of L(n, (1, a)) for each a in a_values (default 0..n-1), exactly."""
    a_all = np.arange(n, dtype=np.int64) if a_values is None else np.asarray(a_values, dtype=np.int64)
    out = np.empty(len(a_all), dtype=object if n > 2**30 else np.int64)
    chunk = 1 << 16
    for start in range(0, len(a_all), chunk):
        a = a_all[start:start + chunk]
        ones = np.ones_like(a)
        out[start:start + chunk] = reduce_min_q(ones, a, np.zeros_like(a), np.full_like(a, n), aspect, n)
        if progress:
            progress(min(start + chunk, len(a_all)), len(a_all))
    return out


def _check(n: int, family: str) -> None:
    if n < 2:
        raise ValueError(f"n = {n}: a lattice search needs at least 2 points")
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} (choose from {', '.join(FAMILIES)})")


def search(n: int, family: str = "korobov", aspect: Aspect = SQUARE, progress: Progress = None) -> SearchResult:
    """The maximized-minimum-distance lattice of n points in the given family."""
    _check(n, family)
    if family == "general":
        return _search_general(n, aspect, progress)
    # L(n, a) and L(n, n - a) are mirror images (y -> -y) with equal distances, so a <= n/2 suffices;
    # the smaller of two tied mirror partners is always in that half.
    a = np.arange(1, n // 2 + 1, dtype=np.int64)
    if family == "coprime":
        a = a[np.gcd(a, n) == 1]
    d2 = korobov_min_dist2(n, aspect, a, progress)
    best = int(d2.max())
    a_best = int(a[np.flatnonzero(d2 == best)[0]])
    return SearchResult(n, family, aspect, (1, a_best), best, len(a))


def canonical_generator(n: int, d: int, y0: int) -> tuple[int, int]:
    """Lexicographically smallest generator g in [0, n)^2 of the lattice with HNF (d, y0), (0, n/d)."""
    m = n // d
    if m == 1:
        return (0, 1)
    # g1 = d is the smallest nonzero first coordinate; g2 runs through y0 + t*m, and a generator
    # needs gcd(d, g2) = 1 (one exists by the Chinese remainder theorem when gcd(d, m, y0) = 1).
    for t in range(d):
        if gcd(d, y0 + t * m) == 1:
            return (d, y0 + t * m)
    raise ValueError(f"HNF ({d}, {y0}), (0, {m}) is not a rank-1 lattice")


def general_lattices(n: int):
    """Yield (d, y0 array) for every rank-1 lattice with n distinct points, by HNF."""
    for d in (k for k in range(1, n + 1) if n % k == 0):
        m = n // d
        y0 = np.arange(m, dtype=np.int64)
        yield d, y0[np.gcd(np.gcd(y0, m), d) == 1]


def general_count(n: int) -> int:
    return sum(len(y0) for _, y0 in general_lattices(n))


def _search_general(n: int, aspect: Aspect, progress: Progress) -> SearchResult:
    total = general_count(n)
    best, best_key, done = -1, None, 0
    for d, y0 in general_lattices(n):
        if len(y0):
            d2 = reduce_min_q(np.full_like(y0, d), y0, np.zeros_like(y0), np.full_like(y0, n // d), aspect, n)
            top = int(d2.max())
            if top >= best:
                # canonical generators only for this divisor's maximizers; ties: Korobov form
                # (d = 1, key a) before everything else, then the smallest generator
                keys = [(0 if d == 1 else 1, canonical_generator(n, d, int(y))) for y in y0[d2 == top]]
                key = min(keys)
                if top > best or key < best_key:
                    best, best_key = top, key
            done += len(y0)
        if progress:
            progress(done, total)
    return SearchResult(n, "general", aspect, best_key[1], best, total)


def fibonacci(k: int) -> tuple[int, tuple[int, int]]:
    """The Fibonacci lattice (n, g) = (F_k, (1, F_{k-1})), F_1 = F_2 = 1, k >= 2."""
    if k < 2:
        raise ValueError(f"Fibonacci lattices need k >= 2, not {k}")
    f_prev, f = 1, 1
    for _ in range(k - 2):
        f_prev, f = f, f + f_prev
    return f, (1, f_prev)
