"""One rank-1 lattice L(n, g) with shift Delta on a W:H rectangle, and what is derived from it."""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from math import gcd, sqrt

import numpy as np

from .basis import hex_bound_holds, point_count, reduced_basis
from .norm import SQUARE, Aspect
from .voronoi import covering_radius2, voronoi_cell


@dataclass(frozen=True)
class Rank1Lattice:
    """L(n, g) + Delta: the points x_i = (i*g/n + Delta) mod 1, i = 0..n-1, stretched to W:H."""

    n: int
    g: tuple[int, int]
    shift: tuple[Fraction, Fraction] = (Fraction(0), Fraction(0))
    aspect: Aspect = SQUARE

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n = {self.n} must be positive")
        object.__setattr__(self, "g", (int(self.g[0]) % self.n, int(self.g[1]) % self.n))
        object.__setattr__(self, "shift", (Fraction(self.shift[0]), Fraction(self.shift[1])))

    @classmethod
    def korobov(cls, n: int, a: int, **kw) -> "Rank1Lattice":
        return cls(n, (1, a), **kw)

    @property
    def distinct_points(self) -> int:
        return point_count(self.n, self.g)

    @cached_property
    def basis(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """Minkowski-reduced basis of the scaled lattice (units of 1/n)."""
        return reduced_basis(self.n, self.g, self.aspect)

    @property
    def min_dist2(self) -> int:
        """Exact W^2 x^2 + H^2 y^2 of the shortest vector, x, y in units of 1/n."""
        return self.aspect.q(self.basis[0])

    @property
    def min_dist(self) -> float:
        """Minimum distance on the unit square, or on the unit-height W:H rectangle."""
        return sqrt(self.min_dist2) / (self.n * self.aspect.h)

    @property
    def hex_ratio(self) -> float:
        """min_dist over that of a hexagonal lattice of the same density (1 is hexagonal)."""
        return sqrt(self.min_dist2 * sqrt(3) / (2 * self.n * self.aspect.w * self.aspect.h))

    @property
    def within_hex_bound(self) -> bool:
        return hex_bound_holds(self.n, self.min_dist2, self.aspect)

    @cached_property
    def covering_radius2(self) -> Fraction:
        """Exact squared circumradius of the Voronoi cell, in the units of min_dist2."""
        return covering_radius2(*self.basis, self.aspect)

    @property
    def covering_radius(self) -> float:
        """r(n, g) on the unit square or unit-height rectangle (paper Definition 1)."""
        return sqrt(self.covering_radius2) / (self.n * self.aspect.h)

    @cached_property
    def voronoi_cell(self) -> list[tuple[Fraction, Fraction]]:
        """Exact vertices (counter-clockwise) of the cell of 0, in lattice units of 1/n."""
        return voronoi_cell(*self.basis, self.aspect)

    def scaled_points(self) -> np.ndarray:
        """(n, 2) integers i*g mod n, unshifted."""
        i = np.arange(self.n, dtype=np.int64)
        return np.stack([(i * self.g[0]) % self.n, (i * self.g[1]) % self.n], axis=1)

    def points(self) -> np.ndarray:
        """(n, 2) floats in [0, 1)^2: the shifted points, for drawing and placement."""
        p = self.scaled_points() / self.n + np.array([float(self.shift[0]), float(self.shift[1])])
        return p % 1.0

    def centred_shift(self) -> tuple[Fraction, Fraction]:
        """The shift that centres the points' bounding box in the unit square (as the paper does).

        The unshifted coordinates along an axis are the multiples of d/n with d = gcd(g_k, n), so
        the box spans [0, 1 - d/n] and the centring shift is d / (2n).
        """
        return tuple(Fraction(gcd(gk, self.n) if gk else self.n, 2 * self.n) for gk in self.g)

    def report(self, family: str | None = None) -> dict:
        """The facts `latpanel lattice search --json` prints."""
        r2 = self.covering_radius2
        return {
            "n": self.n,
            "family": family,
            "aspect": self.aspect.as_list(),
            "g": list(self.g),
            "a": self.g[1] if self.g[0] == 1 else None,
            "min_dist2": self.min_dist2,
            "min_dist": self.min_dist,
            "hex_ratio": self.hex_ratio,
            "covering_radius": self.covering_radius,
            "covering_radius2": [r2.numerator, r2.denominator],
            "basis": [list(self.basis[0]), list(self.basis[1])],
            "shift": [[s.numerator, s.denominator] for s in self.shift],  # exact, like covering_radius2
        }
