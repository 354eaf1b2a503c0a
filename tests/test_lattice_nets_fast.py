"""The O(b^2) net shift test against the general checker beyond the small bases, the search against
a brute force over every candidate and shift, and the search's progress."""
from math import gcd

import numpy as np
import pytest
from bruteforce import korobov_all_pairs

from latpanel.lattice.nets import is_net, net_offsets, net_search, net_shifts, shifted_points


@pytest.mark.parametrize("b", [8, 9, 12, 16])
def test_shifts_agree_with_the_checker(b):
    n = b * b
    rng = np.random.default_rng(b)
    coprime = [a for a in range(1, n) if gcd(a, n) == 1]
    for a in list(rng.choice(coprime, 12, replace=False)) + [2, b, b + 1]:
        a = int(a)
        every = [(s1, s2) for s2 in range(b) for s1 in range(b)
                 if is_net(*shifted_points(n, (1, a), (s1, s2)), n, b, 2)]
        assert net_shifts(b, a) == every, (b, a)
        # offsets: c is good exactly when the points (j, (j*a + c) mod n) are a net
        good = net_offsets(b, a)
        for c in rng.choice(n, 8, replace=False):
            assert good[c] == is_net(np.arange(n), (np.arange(n) * a + c) % n, n, b, 2), (b, a, c)


@pytest.mark.parametrize("b", [4, 6, 8])
def test_search_equals_brute_force(b):
    n = b * b
    d2 = korobov_all_pairs(n)  # distances from the point sets, no bases
    for a in sorted((a for a in range(1, n) if gcd(a, n) == 1), key=lambda a: (-int(d2[a]), a)):
        shifts = [(s1, s2) for s2 in range(b) for s1 in range(b)
                  if is_net(*shifted_points(n, (1, a), (s1, s2)), n, b, 2)]
        if shifts:
            break
    result = net_search(b)
    assert (result.a, result.shift, result.min_dist2) == (a, shifts[0], int(d2[a]))


def test_progress_rises_to_its_total():
    calls = []
    result = net_search(64, lambda done, total: calls.append((done, total)))
    assert result is not None and len(calls) > 2
    totals = {t for _, t in calls}
    assert len(totals) == 1
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == totals.pop()
