"""(0,2,2)-net search speed: `latpanel lattice net --base B` against the O(B^3)-per-candidate test
it replaced, and the whole command against a bare start.

Figures (measured in this run, B = --base, default 128, n = B^2 = 16384):
- net_search: `nets.net_search(B)` (best of 3) against the former per-candidate test (every offset's
  columns checked, O(B^3); kept below as `cubic_offsets`) over the same candidates in the same order
  up to the same winner, measured once; ratio = former / now (times faster).
- lattice_net_command: the whole `latpanel lattice net --base B` process against a bare
  `python -c "import numpy"`; ratio = command / bare start.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from math import gcd
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

from latpanel.lattice.nets import net_search
from latpanel.lattice.norm import SQUARE
from latpanel.lattice.search import korobov_min_dist2


def cubic_offsets(b: int, a: int) -> np.ndarray:
    """The former net_offsets: fits[t] for all n values of t, then every column of every offset."""
    n = b * b
    if gcd(a, n) != 1:
        return np.zeros(n, dtype=bool)
    t = np.arange(n, dtype=np.int64)
    v = np.arange(b, dtype=np.int64)
    rows = ((t[:, None] + v[None, :] * a) % n) // b
    hits = np.bincount((t[:, None] * b + rows).ravel(), minlength=n * b).reshape(n, b)
    fits = (hits == 1).all(axis=1)
    u = np.arange(b, dtype=np.int64)
    return fits[(u[:, None] * b * a + t[None, :]) % n].all(axis=0)


def former_search(b: int) -> int:
    n = b * b
    d2 = korobov_min_dist2(n, SQUARE)
    for a in sorted((a for a in range(1, n) if gcd(a, n) == 1), key=lambda a: (-int(d2[a]), a)):
        good = cubic_offsets(b, a)
        s1, s2 = np.meshgrid(np.arange(b), np.arange(b))
        if good[(s2 - s1 * a) % n].any():
            return a
    raise SystemExit(f"bench/lattice_net.py: no net for base {b}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=int, default=128)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    b = args.base
    now = best_of(lambda: net_search(b))
    t0 = time.perf_counter()
    assert former_search(b) == net_search(b).a
    former = time.perf_counter() - t0
    latpanel = Path(sys.executable).with_name("latpanel")
    command = best_of(lambda: subprocess.run([str(latpanel), "lattice", "net", "--base", str(b)], check=True,
                                             capture_output=True))
    bare = best_of(lambda: subprocess.run([sys.executable, "-c", "import numpy"], check=True))
    emit([
        record(f"net_search b={b}", now, "s", "former O(b^3)-per-candidate test", former, former / now),
        record(f"lattice_net_command b={b}", command, "s", "python -c 'import numpy'", bare, command / bare),
    ], args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
