"""The exact positions of a module's cells: the shifted lattice points as integer numerators.

Cell i sits at ((i*g1 mod n)/n + s1, (i*g2 mod n)/n + s2) mod 1. The shifts are stored as JSON
floats, which are dyadic rationals, so Fraction(float) is exact and a common denominator D turns
every coordinate into an integer numerator over n*D. Sorting and geometry then never round.
"""
from __future__ import annotations

from fractions import Fraction
from math import lcm


def shift_fractions(shift) -> tuple[Fraction, Fraction]:
    """The exact value of each stored shift coordinate."""
    return Fraction(shift[0]), Fraction(shift[1])


def exact_points(n: int, g, shift) -> tuple[int, list[tuple[int, int]]]:
    """(den, [(X_i, Y_i)]) with cell i at (X_i / den, Y_i / den) in the unit square, den = n*D."""
    s1, s2 = shift_fractions(shift)
    d = lcm(s1.denominator, s2.denominator)
    den = n * d
    o1, o2 = int(s1 * den), int(s2 * den)
    return den, [(((i * g[0]) % n * d + o1) % den, ((i * g[1]) % n * d + o2) % den) for i in range(n)]
