"""The demultiplexer map: which scan line and chain position drives each cell of a module.

A map is a table [(scan_line, chain_pos)] indexed by the cell's lattice index i. The rules are
shorthands that expand to a table:
- rows: cells by y descending (scan line 0 at the top, as on HUB75), then x ascending, then i;
- columns: cells by x ascending, then y descending, then i;
- index: cells in lattice index order.
The k-th cell of that order goes to scan line k // columns, chain position k % columns. Orders are
decided on the exact integer coordinates of points.exact_points, never on floats.
"""
from __future__ import annotations

from .points import exact_points

RULES = ("rows", "columns", "index")


def rule_order(rule: str, n: int, g, shift) -> list[int]:
    """Lattice indices of the module's cells in the order the rule assigns them."""
    _, pts = exact_points(n, g, shift)
    if rule == "rows":
        return sorted(range(n), key=lambda i: (-pts[i][1], pts[i][0], i))
    if rule == "columns":
        return sorted(range(n), key=lambda i: (pts[i][0], -pts[i][1], i))
    if rule == "index":
        return list(range(n))
    raise ValueError(f"unknown demux rule {rule!r}")


def expand_rule(rule: str, n: int, g, shift, columns: int) -> list[tuple[int, int]]:
    """The explicit table of a rule: table[i] = (scan_line, chain_pos) of cell i."""
    table = [(0, 0)] * n
    for k, i in enumerate(rule_order(rule, n, g, shift)):
        table[i] = (k // columns, k % columns)
    return table


def inverse(table, scan_lines: int, columns: int) -> list[list[int]]:
    """cell[line][pos] for a bijective table."""
    cell = [[-1] * columns for _ in range(scan_lines)]
    for i, (line, pos) in enumerate(table):
        cell[line][pos] = i
    return cell
