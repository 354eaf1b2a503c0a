"""The weighted Euclidean norm of a W:H rectangle, on integer lattice vectors.

A rank-1 lattice lives in the unit square; a panel module is a W:H rectangle. Stretching the unit
square onto the rectangle turns the Euclidean length of a scaled lattice vector (x, y) (units of 1/n)
into sqrt(W^2 x^2 + H^2 y^2) (units of 1/n of the aspect unit). Every decision is made on that exact
integer quadratic form; only reports convert to floats.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import gcd


@dataclass(frozen=True)
class Aspect:
    """A W:H rectangle in lowest terms; Aspect(1, 1) is the unit square."""

    w: int = 1
    h: int = 1

    def __post_init__(self) -> None:
        if self.w <= 0 or self.h <= 0:
            raise ValueError(f"aspect {self.w}:{self.h} must be positive")
        if gcd(self.w, self.h) != 1:
            raise ValueError(f"aspect {self.w}:{self.h} is not in lowest terms")

    @classmethod
    def of(cls, width, height) -> "Aspect":
        """The aspect of a width x height rectangle (ints, Fractions or decimal strings), reduced."""
        fw, fh = Fraction(str(width)), Fraction(str(height))
        if fw <= 0 or fh <= 0:
            raise ValueError(f"rectangle {width} x {height} must have positive sides")
        ratio = fw / fh
        return cls(ratio.numerator, ratio.denominator)

    @property
    def w2(self) -> int:
        return self.w * self.w

    @property
    def h2(self) -> int:
        return self.h * self.h

    def q(self, v) -> int:
        """Squared weighted length of the integer vector v."""
        return self.w2 * v[0] * v[0] + self.h2 * v[1] * v[1]

    def dot(self, u, v) -> int:
        """Weighted inner product of two integer vectors."""
        return self.w2 * u[0] * v[0] + self.h2 * u[1] * v[1]

    def as_list(self) -> list[int]:
        return [self.w, self.h]

    def __str__(self) -> str:
        return f"{self.w}:{self.h}"


SQUARE = Aspect(1, 1)
