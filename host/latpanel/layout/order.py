"""The chain (or select) order of a panel's module grid positions."""
from __future__ import annotations

ORDERS = ("rows", "serpentine")


def expand_order(order, grid) -> list[tuple[int, int]]:
    """The explicit [(col, row)] list of an order name, or the given list as tuples.

    rows: row 0 (the bottom row) left to right, then row 1, ...; serpentine: like rows, but odd rows
    run right to left, so a chain cable never has to cross the panel.
    """
    cols, rows = grid
    if order == "rows":
        return [(c, r) for r in range(rows) for c in range(cols)]
    if order == "serpentine":
        return [(c if r % 2 == 0 else cols - 1 - c, r) for r in range(rows) for c in range(cols)]
    return [(int(c), int(r)) for c, r in order]
