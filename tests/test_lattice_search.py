"""Lattice searches against the paper's values and against brute force over the point sets."""
from math import gcd

import numpy as np
import pytest

from bruteforce import general_through_origin, korobov_all_pairs
from latpanel.lattice import Aspect, Rank1Lattice, fibonacci, hex_bound_holds, min_dist2, search
from latpanel.lattice.search import general_count, korobov_min_dist2

SQUARE = Aspect(1, 1)
WIDE = Aspect(2, 1)


def best_korobov_brute(n, aspect, coprime=False):
    d2 = korobov_all_pairs(n, aspect.w, aspect.h)
    a = [a for a in range(1, n) if not coprime or gcd(a, n) == 1]
    top = max(d2[a] for a in a)
    return top, min(x for x in a if d2[x] == top)


def best_general_brute(n, aspect):
    d2 = general_through_origin(n, aspect.w, aspect.h)
    top = d2.max()
    g1, g2 = np.nonzero(d2 == top)
    keys = [(0 if x == 1 else 1, (int(x), int(y))) for x, y in zip(g1, g2)]
    return int(top), min(keys)[1]


@pytest.mark.parametrize("aspect,n_max", [(SQUARE, 200), (WIDE, 128)])
def test_korobov_and_coprime_searches_equal_all_pairs_brute_force(aspect, n_max):
    for n in range(2, n_max + 1):
        brute = korobov_all_pairs(n, aspect.w, aspect.h)
        np.testing.assert_array_equal(korobov_min_dist2(n, aspect)[1:], brute[1:], err_msg=f"n={n}")
        for family, coprime in (("korobov", False), ("coprime", True)):
            top, a = best_korobov_brute(n, aspect, coprime)
            r = search(n, family, aspect)
            assert (r.min_dist2, r.g) == (top, (1, a)), (n, family)
            assert hex_bound_holds(n, r.min_dist2, aspect)


@pytest.mark.parametrize("aspect,n_max", [(SQUARE, 200), (WIDE, 128)])
def test_general_search_equals_brute_force_over_all_generators(aspect, n_max):
    for n in range(2, n_max + 1):
        top, g = best_general_brute(n, aspect)
        r = search(n, "general", aspect)
        assert (r.min_dist2, r.g) == (top, g), n
        assert hex_bound_holds(n, r.min_dist2, aspect)
        assert r.min_dist2 >= search(n, "korobov", aspect).min_dist2


def test_general_family_counts_each_point_set_once():
    # the cyclic subgroups of order n of Z_n^2 number n * prod_{p | n} (1 + 1/p)
    for n in range(2, 80):
        brute = {frozenset(((i * g1) % n, (i * g2) % n) for i in range(n))
                 for g1 in range(n) for g2 in range(n) if gcd(gcd(g1, g2), n) == 1}
        assert general_count(n) == len(brute), n


def test_paper_lattices_are_max_min_distance_korobov():
    assert search(32, "korobov").g == (1, 7)
    assert search(576, "korobov").g == (1, 155)
    assert search(1 << 20, "korobov").g == (1, 195638)


def test_fibonacci_34_is_best_coprime_but_a_non_coprime_korobov_lattice_beats_it():
    n, g = fibonacci(9)
    assert (n, g) == (34, (1, 21))
    coprime = search(34, "coprime")
    assert coprime.min_dist2 == min_dist2(34, g)  # a = 13 is its mirror image, the smaller tie
    korobov = search(34, "korobov")
    assert korobov.min_dist2 > coprime.min_dist2
    assert gcd(34, korobov.g[1]) > 1


def test_n56_general_reaches_64_where_korobov_reaches_58():
    assert search(56, "korobov").min_dist2 == 58
    general = search(56, "general")
    assert general.min_dist2 == 64
    assert general.g == (4, 7)  # the Cools-Reztsov lattice (M, F) = (4, 7), n = 2 * 7 * 4
    assert general.a is None


def test_every_result_respects_the_hexagonal_bound_and_report_is_consistent():
    for n in (2, 3, 7, 64, 256, 1000, 4096):
        for family in ("korobov", "coprime", "general"):
            for aspect in (SQUARE, WIDE, Aspect(16, 9)):
                r = search(n, family, aspect)
                lat = Rank1Lattice(n, r.g, aspect=aspect)
                assert lat.min_dist2 == r.min_dist2
                assert lat.within_hex_bound
                assert 0 < lat.hex_ratio <= 1
                assert lat.covering_radius >= lat.min_dist / 2


def test_large_coordinates_fall_back_to_exact_python_integers():
    n = (1 << 31) + 11
    a = [1, 2, 12345, 987654321, n - 1]
    fast = korobov_min_dist2(n, Aspect(7, 5), a)
    assert fast.dtype == object
    assert list(fast) == [min_dist2(n, (1, x), Aspect(7, 5)) for x in a]


def test_bad_arguments_raise():
    with pytest.raises(ValueError):
        search(1)
    with pytest.raises(ValueError):
        search(10, "hexagonal")
    with pytest.raises(ValueError):
        fibonacci(1)
