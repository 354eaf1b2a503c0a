"""(0,2,2)-nets: the search reproduces the paper's Table 1, and the checker is exact."""
import numpy as np
import pytest

from latpanel.lattice.nets import is_net, net_search, net_shifts, shifted_points

TABLE_1 = {2: (1, (1, 0)), 3: (2, (1, 1)), 5: (7, (2, 2)), 7: (6, (5, 1)), 11: (36, (5, 5)),
           13: (70, (6, 6)), 17: (80, (2, 4)), 19: (100, (14, 15)), 23: (120, (0, 2)),
           29: (150, (7, 8)), 31: (210, (7, 9))}


@pytest.mark.parametrize("b", sorted(TABLE_1))
def test_net_search_reproduces_table_1(b):
    a, table_shift = TABLE_1[b]
    result = net_search(b)
    assert (result.n, result.a) == (b * b, a)
    # the paper's shift and ours both make the lattice a net (the table lists one of several)
    assert table_shift in net_shifts(b, a)
    assert is_net(*shifted_points(b * b, (1, a), result.shift), b * b, b, 2)


def brute_is_net(xs, ys, den, b, m, t):
    """Definition, point by point with exact rational box tests."""
    from fractions import Fraction

    for d1 in range(m - t + 1):
        d2 = m - t - d1
        for i in range(b**d1):
            for j in range(b**d2):
                inside = sum(1 for x, y in zip(xs, ys)
                             if Fraction(i, b**d1) <= Fraction(int(x), den) < Fraction(i + 1, b**d1)
                             and Fraction(j, b**d2) <= Fraction(int(y), den) < Fraction(j + 1, b**d2))
                if inside != b**t:
                    return False
    return True


def test_checker_agrees_with_the_definition():
    rng = np.random.default_rng(1)
    for b in (2, 3, 4):
        n = b * b
        for a in range(n):
            for s in [(0, 0), (1, 0), tuple(rng.integers(0, b, 2))]:
                xs, ys = shifted_points(n, (1, a), s)
                assert is_net(xs, ys, n, b, 2) == brute_is_net(xs, ys, n, b, 2, 0), (b, a, s)
    # a (1, 3, 2)-net example: t = 1 over base 2 with 8 points
    xs, ys = np.arange(8) * 2, (np.arange(8) * 3 % 8) * 2
    assert is_net(xs, ys, 16, 2, 3, 1) == brute_is_net(xs, ys, 16, 2, 3, 1)


def test_fast_shift_search_agrees_with_the_checker_on_every_shift():
    for b in range(2, 8):
        n = b * b
        for a in range(n):
            every = [(s1, s2) for s2 in range(b) for s1 in range(b)
                     if is_net(*shifted_points(n, (1, a), (s1, s2)), n, b, 2)]
            assert net_shifts(b, a) == every, (b, a)


def test_unshifted_lattice_is_not_a_net_and_wrong_counts_fail():
    assert not is_net(*shifted_points(25, (1, 7), (0, 0)), 25, 5, 2)
    assert not is_net([0, 1, 2], [0, 1, 2], 4, 2, 2)
