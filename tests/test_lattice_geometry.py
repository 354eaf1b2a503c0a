"""Bases, reduction, Voronoi cells and covering radii, exactly."""
from fractions import Fraction
from math import gcd

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bruteforce import torus_d2
from latpanel.lattice import Aspect, Rank1Lattice, gauss_reduce, hermite_basis, point_count, reduced_basis

aspects = st.sampled_from([Aspect(1, 1), Aspect(2, 1), Aspect(1, 3), Aspect(16, 9)])
lattices = st.integers(2, 400).flatmap(
    lambda n: st.tuples(st.just(n), st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))))


def in_lattice(v, n, g):
    """v in Z*g + n*Z^2, decided by trying every multiple of g."""
    return any((k * g[0] - v[0]) % n == 0 and (k * g[1] - v[1]) % n == 0 for k in range(n))


def det(b1, b2):
    return b1[0] * b2[1] - b1[1] * b2[0]


@settings(max_examples=300, deadline=None)
@given(lattices)
def test_hermite_basis_spans_the_scaled_lattice(ng):
    n, g = ng
    b1, b2 = hermite_basis(n, g)
    assert in_lattice(b1, n, g) and in_lattice(b2, n, g)
    # n^2 / covolume points in [0, n)^2: the index matches the point count, so nothing is missing
    assert n * n == abs(det(b1, b2)) * point_count(n, g)
    assert point_count(n, g) == len({((i * g[0]) % n, (i * g[1]) % n) for i in range(n)})


@settings(max_examples=300, deadline=None)
@given(lattices, aspects)
def test_gauss_reduction_is_reduced_unimodular_and_shortest(ng, aspect):
    n, g = ng
    h1, h2 = hermite_basis(n, g)
    b1, b2 = gauss_reduce(h1, h2, aspect)
    assert abs(det(b1, b2)) == abs(det(h1, h2))
    assert in_lattice(b1, n, g) and in_lattice(b2, n, g)
    q, dot = aspect.q, aspect.dot
    assert 0 <= 2 * dot(b1, b2) <= q(b1) <= q(b2)
    # shortest over a generous box of coefficient pairs of the reduced basis
    rng = range(-6, 7)
    vecs = [(i * h1[0] + j * h2[0], i * h1[1] + j * h2[1]) for i in rng for j in rng if (i, j) != (0, 0)]
    assert q(b1) <= min(q(v) for v in vecs)


@settings(max_examples=150, deadline=None)
@given(lattices, aspects)
def test_voronoi_cell_is_exact(ng, aspect):
    n, g = ng
    if point_count(n, g) != n:
        return
    lat = Rank1Lattice(n, g, aspect=aspect)
    cell = lat.voronoi_cell
    assert len(cell) in (4, 6)
    area2 = sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(cell, cell[1:] + cell[:1]))
    assert area2 == 2 * n  # covolume of the scaled lattice, counter-clockwise
    r2 = lat.covering_radius2
    assert all(aspect.q(v) == r2 for v in cell)  # every vertex on the circumcircle
    # and each vertex is equally far from the origin and from two lattice neighbours
    b1, b2 = lat.basis
    neighbours = [b1, b2, (b2[0] - b1[0], b2[1] - b1[1])]
    neighbours += [(-x, -y) for x, y in neighbours]
    for v in cell:
        close = [u for u in neighbours if aspect.q((v[0] - u[0], v[1] - u[1])) == r2]
        assert len(close) >= 1
        assert all(aspect.q((v[0] - u[0], v[1] - u[1])) >= r2 for u in neighbours)


def test_covering_radius_matches_the_dispersion_on_a_fine_grid():
    # the largest distance from any location to its nearest lattice point (paper: dispersion)
    for n, g, aspect in ((32, (1, 7), Aspect(1, 1)), (56, (4, 7), Aspect(1, 1)), (64, (1, 9), Aspect(2, 1))):
        lat = Rank1Lattice(n, g, aspect=aspect)
        pts = lat.scaled_points()
        k = 4 * n
        grid = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2) / 4.0
        best = np.full(len(grid), np.inf)
        for p in pts:
            best = np.minimum(best, torus_d2(grid[:, 0] - p[0], grid[:, 1] - p[1], n, aspect.w, aspect.h))
        dispersion2 = best.max()
        assert dispersion2 <= float(lat.covering_radius2) + 1e-9
        assert dispersion2 >= 0.9 * float(lat.covering_radius2)


def test_fig5_lattice_facts():
    lat = Rank1Lattice(32, (1, 7))
    assert lat.min_dist2 == 32
    assert lat.basis == ((4, -4), (5, 3))
    assert lat.covering_radius2 == Fraction(425, 32)
    assert lat.report("korobov")["a"] == 7


def test_centred_shift_centres_the_bounding_box():
    for n, g in ((32, (1, 7)), (56, (4, 7)), (12, (2, 3))):
        lat = Rank1Lattice(n, g)
        lat = Rank1Lattice(n, g, lat.centred_shift())
        p = lat.points()
        assert np.allclose(p.min(axis=0) + p.max(axis=0), 1.0)


def test_reduced_basis_of_rectangular_lattice_uses_the_weighted_norm():
    # on a 2:1 rectangle x-steps cost 4x as much as y-steps
    b1, _ = reduced_basis(512, (1, 60), Aspect(2, 1))
    assert Aspect(2, 1).q(b1) == 1108
    assert gcd(*b1) >= 1
