"""Integer bases of scaled rank-1 lattices and their Lagrange-Gauss reduction.

The points i*g/n mod 1 of L(n, g), scaled by n, are the lattice Z*g + n*Z^2 reduced mod n. Its basis
in Hermite normal form is (d, y0), (0, m) with d = gcd(g1, n); reducing that basis (Lagrange-Gauss,
the two-dimensional Minkowski reduction) gives the shortest vector, i.e. the minimum distance.
All arithmetic is on Python integers, so every comparison is exact.
"""
from __future__ import annotations

from math import gcd

from .norm import SQUARE, Aspect

Vec = tuple[int, int]


def ext_gcd(a: int, b: int) -> tuple[int, int, int]:
    """(d, u, v) with u*a + v*b = d = gcd(a, b) >= 0."""
    old_r, r, old_u, u, old_v, v = a, b, 1, 0, 0, 1
    while r:
        k = old_r // r
        old_r, r = r, old_r - k * r
        old_u, u = u, old_u - k * u
        old_v, v = v, old_v - k * v
    if old_r < 0:
        old_r, old_u, old_v = -old_r, -old_u, -old_v
    return old_r, old_u, old_v


def point_count(n: int, g: Vec) -> int:
    """How many distinct points i*g/n mod 1 (i = 0..n-1) the generator gives: n / gcd(g1, g2, n)."""
    return n // gcd(gcd(g[0] % n, g[1] % n), n)


def hermite_basis(n: int, g: Vec) -> tuple[Vec, Vec]:
    """Basis (d, y0), (0, m) with 0 <= y0 < m of the scaled lattice Z*g + n*Z^2.

    Works for every generator, including gcd(g1, n) > 1 and generators that give fewer than n
    points (then d*m = n * gcd(g1, g2, n)).
    """
    if n < 1:
        raise ValueError(f"n = {n} must be positive")
    g1, g2 = g[0] % n, g[1] % n
    d, u, _ = ext_gcd(g1, n)  # d = gcd(g1, n) = u*g1 + v*n; d = n when g1 = 0
    m = (n // d) * gcd(d, g2)  # the y-coordinates of lattice vectors with x = 0 form m*Z
    return (d, (u * g2) % m), (0, m)


def round_div(p: int, q: int) -> int:
    """Nearest integer to p/q for q > 0 (halves round up), exactly."""
    return (2 * p + q) // (2 * q)


def gauss_reduce(b1: Vec, b2: Vec, aspect: Aspect = SQUARE) -> tuple[Vec, Vec]:
    """Lagrange-Gauss reduction of a 2D integer basis under the weighted norm.

    Returns (b1, b2): b1 a shortest nonzero vector, b2 a shortest vector independent of b1, with
    0 <= 2<b1, b2> <= |b1|^2 <= |b2|^2, b1 pointing into the right half plane (x > 0, or x = 0 and
    y > 0). The triangle 0, b1, b2 is then a Delaunay triangle of the lattice.
    """
    q = aspect.q
    if b1[0] * b2[1] - b1[1] * b2[0] == 0:
        raise ValueError(f"basis {b1}, {b2} is degenerate")
    if q(b1) > q(b2):
        b1, b2 = b2, b1
    while True:
        q1 = q(b1)
        mu = round_div(aspect.dot(b1, b2), q1)
        b2 = (b2[0] - mu * b1[0], b2[1] - mu * b1[1])
        if q(b2) >= q1:
            break
        b1, b2 = b2, b1
    if b1[0] < 0 or (b1[0] == 0 and b1[1] < 0):
        b1 = (-b1[0], -b1[1])
    if aspect.dot(b1, b2) < 0:
        b2 = (-b2[0], -b2[1])
    return b1, b2


def reduced_basis(n: int, g: Vec, aspect: Aspect = SQUARE) -> tuple[Vec, Vec]:
    """Minkowski-reduced basis of the scaled lattice of L(n, g)."""
    return gauss_reduce(*hermite_basis(n, g), aspect)


def min_dist2(n: int, g: Vec, aspect: Aspect = SQUARE) -> int:
    """Exact squared minimum distance W^2 x^2 + H^2 y^2 of L(n, g), x, y in units of 1/n."""
    return aspect.q(reduced_basis(n, g, aspect)[0])


def hex_bound_holds(n: int, dist2: int, aspect: Aspect = SQUARE) -> bool:
    """The hexagonal packing bound dist2 <= 2*n*W*H/sqrt(3), decided exactly (squared)."""
    return 3 * dist2 * dist2 <= 4 * n * n * aspect.w2 * aspect.h2
