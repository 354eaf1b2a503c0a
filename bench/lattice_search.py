"""Lattice search speed: the vectorized exact search against a plain per-lattice Python loop.

Figures (all measured in this run):
- korobov_search: `search(n, "korobov")` for n = --cells (default 2^20, the paper's L(1048576, 195638))
  against a plain Python loop of Lagrange reductions over every a; ratio = loop time / search time.
- lattice_search_command: the whole `latpanel lattice search --cells n` process against a bare
  `python -c "import numpy"` start; ratio = command / bare start (the search's share of the wait).
- general_search: `search(m, "general")` for m = --general-cells (default 2^16) against the plain loop
  over the same Hermite-normal-form lattices; ratio = loop / search.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from benchlib import best_of, emit, record

from latpanel.lattice.basis import gauss_reduce, min_dist2
from latpanel.lattice.norm import SQUARE
from latpanel.lattice.search import general_lattices, search


def plain_korobov_loop(n: int) -> int:
    return max(range(1, n), key=lambda a: (min_dist2(n, (1, a)), -a))


def plain_general_loop(n: int) -> int:
    best = 0
    for d, y0s in general_lattices(n):
        for y0 in y0s.tolist():
            b1, _ = gauss_reduce((d, y0), (0, n // d), SQUARE)
            best = max(best, SQUARE.q(b1))
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=1 << 20)
    ap.add_argument("--general-cells", type=int, default=1 << 16)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    n, m = args.cells, args.general_cells

    fast = best_of(lambda: search(n, "korobov"))
    loop = best_of(lambda: plain_korobov_loop(n), repeat=1)

    latpanel = Path(sys.executable).with_name("latpanel")
    cmd = [str(latpanel), "lattice", "search", "--cells", str(n)]
    command = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True))
    bare = best_of(lambda: subprocess.run([sys.executable, "-c", "import numpy"], check=True))

    general = best_of(lambda: search(m, "general"))
    general_loop = best_of(lambda: plain_general_loop(m), repeat=1)

    emit([
        record(f"korobov_search n={n}", fast, "s", "plain Python loop of Lagrange reductions", loop,
               loop / fast),
        record(f"lattice_search_command n={n}", command, "s", "python -c 'import numpy'", bare,
               command / bare),
        record(f"general_search n={m}", general, "s", "plain Python loop over the same lattices",
               general_loop, general_loop / general),
    ], args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
