"""Demux rules are bijections onto scan lines x columns and follow their written definitions."""
from fractions import Fraction

from hypothesis import given, settings, strategies as st

from latpanel.layout.demux import expand_rule, inverse


def point(i, n, g, shift):
    """Cell i's exact position, straight from the definition (i*g/n + shift) mod 1."""
    return tuple((Fraction(i * g[k] % n, n) + Fraction(shift[k])) % 1 for k in (0, 1))


def expected_order(rule, n, g, shift):
    pts = [point(i, n, g, shift) for i in range(n)]
    if rule == "rows":
        return sorted(range(n), key=lambda i: (-pts[i][1], pts[i][0], i))
    if rule == "columns":
        return sorted(range(n), key=lambda i: (pts[i][0], -pts[i][1], i))
    return list(range(n))


lattices = st.integers(2, 9).flatmap(lambda m: st.tuples(
    st.just(1 << m),
    st.tuples(st.integers(0, (1 << m) - 1), st.integers(0, (1 << m) - 1)),
    st.tuples(*[st.integers(0, 1023).map(lambda k: k / 1024)] * 2),
    st.integers(0, m),
    st.sampled_from(["rows", "columns", "index"]),
))


@settings(max_examples=150, deadline=None)
@given(lattices)
def test_rules_are_bijections_matching_their_definition(case):
    n, g, shift, line_bits, rule = case
    columns = n >> line_bits
    table = expand_rule(rule, n, g, shift, columns)
    assert sorted(table) == [(line, pos) for line in range(n // columns) for pos in range(columns)]
    for k, i in enumerate(expected_order(rule, n, g, shift)):
        assert table[i] == (k // columns, k % columns)
    cell = inverse(table, n // columns, columns)
    assert all(cell[line][pos] == i for i, (line, pos) in enumerate(table))


def test_rows_puts_scan_line_zero_at_the_top():
    n, g, shift = 256, (1, 30), (1 / 512, 1 / 256)
    table = expand_rule("rows", n, g, shift, 16)
    ys = [point(i, n, g, shift)[1] for i in range(n)]
    top = [i for i in range(n) if table[i][0] == 0]
    bottom = [i for i in range(n) if table[i][0] == 15]
    assert min(ys[i] for i in top) > max(ys[i] for i in bottom)
    assert max(ys) == max(ys[i] for i in top)
    # the k-th cell of a line is left of the (k+1)-th when their heights tie
    by_pos = sorted(top, key=lambda i: table[i][1])
    assert all(ys[a] > ys[b] or (ys[a] == ys[b] and point(a, n, g, shift)[0] < point(b, n, g, shift)[0])
               for a, b in zip(by_pos, by_pos[1:]))


def test_index_rule():
    assert expand_rule("index", 8, (1, 3), (0.0, 0.0), 4) == [(0, 0), (0, 1), (0, 2), (0, 3), (1, 0), (1, 1), (1, 2), (1, 3)]
