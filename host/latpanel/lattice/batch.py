"""Lagrange-Gauss reduction of many 2D integer bases at once (numpy).

The same exact algorithm as basis.gauss_reduce, run on arrays: every step is integer arithmetic, so
the minima agree bit for bit with the scalar version. Arrays are int64 while the largest product
provably fits; beyond that they are Python-int object arrays (slower, still exact).
"""
from __future__ import annotations

import numpy as np

from .norm import Aspect

_INT64_SAFE = 2**62


def _dtype_for(max_abs_coord: int, aspect: Aspect):
    # Every |dot|, |q| and 2*dot + q stays below 3 * (W^2 + H^2) * max_abs_coord^2 (the norms only
    # shrink after the first step), so int64 is exact below that bound.
    bound = 3 * (aspect.w2 + aspect.h2) * max_abs_coord * max_abs_coord
    return np.int64 if bound < _INT64_SAFE else object


def reduce_min_q(x1, y1, x2, y2, aspect: Aspect, max_abs_coord: int) -> np.ndarray:
    """Squared weighted length of the shortest vector of each basis (x1, y1), (x2, y2).

    The inputs are integer arrays of equal length; max_abs_coord bounds their absolute values.
    """
    dtype = _dtype_for(max_abs_coord, aspect)
    w2, h2 = aspect.w2, aspect.h2
    x1, y1, x2, y2 = (np.asarray(v).astype(dtype) for v in (x1, y1, x2, y2))
    q1 = w2 * x1 * x1 + h2 * y1 * y1
    q2 = w2 * x2 * x2 + h2 * y2 * y2
    swap = q1 > q2
    x1, x2 = np.where(swap, x2, x1), np.where(swap, x1, x2)
    y1, y2 = np.where(swap, y2, y1), np.where(swap, y1, y2)
    q1 = np.where(swap, q2, q1)
    result = np.empty(len(x1), dtype=dtype)
    idx = np.arange(len(x1))
    while len(idx):
        dot = w2 * x1 * x2 + h2 * y1 * y2
        mu = (2 * dot + q1) // (2 * q1)
        x2 = x2 - mu * x1
        y2 = y2 - mu * y1
        q2 = w2 * x2 * x2 + h2 * y2 * y2
        done = q2 >= q1
        result[idx[done]] = q1[done]
        go = ~done
        # the shorter new vector becomes b1, the old b1 becomes b2
        idx, x1, y1, x2, y2, q1 = idx[go], x2[go], y2[go], x1[go], y1[go], q2[go]
    return result
