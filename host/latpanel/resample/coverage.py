"""The exact area of each convex polygon over each pixel, in numpy: the reference for coverage.c.

The Resampler builds its operator with coverage.c (operator.build), much faster; this
closed form, a different method, is what the tests compare that with.

For a polygon P (counter-clockwise in (u, v)) the area of P inside the quadrant u <= X, v <= Y is, by
Green's theorem, F(X, Y) = -integral over the boundary of [u <= X] min(v, Y) du, and each edge's term
has a closed form (the integral of min(linear, Y) over the part of the edge left of X). A pixel's
share is then the second difference F(i+1, j+1) - F(i, j+1) - F(i+1, j) + F(i, j). Everything is
evaluated at once over a chunk of cells x edges x pixel corners of their bounding boxes (numpy, no
per-pixel loop), in coordinates local to each box so the differences stay accurate.
"""
from __future__ import annotations

import numpy as np

CHUNK_ELEMENTS = 3_000_000  # cells x edges x corners evaluated per numpy pass
MIN_AREA = 1e-12  # shares below this (rounding noise of a zero) are dropped


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _edge_terms(xa, ya, xb, yb, X, Y):
    """Sum over edges of the integral from xa to xb of [x <= X] min(y(x), Y) dx.

    xa..yb: (C, K, 1, 1); X: (1, 1, NX, 1); Y: (1, 1, 1, NY). Returns (C, NX, NY).
    """
    fwd = xb > xa
    lo, hi = np.where(fwd, xa, xb), np.where(fwd, xb, xa)
    ylo, yhi = np.where(fwd, ya, yb), np.where(fwd, yb, ya)
    span = hi - lo
    sgn = np.where(fwd, 1.0, -1.0) * (span > 0)
    slope = np.divide(yhi - ylo, span, out=np.zeros_like(span), where=span > 0)
    q = np.clip(X, lo, hi)  # (C, K, NX, 1)
    length = q - lo
    yq = ylo + slope * length
    d1, d2 = ylo - Y, yq - Y  # (C, K, 1|NX, NY)
    both_pos, both_neg = (d1 >= 0) & (d2 >= 0), (d1 <= 0) & (d2 <= 0)
    pos = np.maximum(np.maximum(d1, d2), 0.0)
    gap = np.abs(d1 - d2)
    excess = np.where(both_pos, 0.5 * (d1 + d2),
                      np.where(both_neg, 0.0, np.divide(pos * pos, 2 * gap, out=np.zeros_like(pos),
                                                        where=gap > 0)))
    term = sgn * length * (0.5 * (ylo + yq) - excess)
    return term.sum(axis=1)


def coverage(polys: list[np.ndarray], width: int, height: int):
    """(cell, pixel, area) of every nonzero share, pixel = v * width + u, sorted by cell then pixel.

    polys: per cell a (k, 2) array of vertices in source pixel coordinates, convex, either orientation.
    Pixels outside [0, width) x [0, height) are left out (their area counts for nothing).
    """
    polys = [p if signed_area(p) >= 0 else p[::-1] for p in (np.asarray(p, float) for p in polys)]
    kmax = max(len(p) for p in polys)
    lo = np.array([np.floor(p.min(axis=0)) for p in polys])
    hi = np.array([np.ceil(p.max(axis=0)) for p in polys])
    i0 = np.clip(lo[:, 0], 0, width).astype(np.int64)
    j0 = np.clip(lo[:, 1], 0, height).astype(np.int64)
    nx = (np.clip(hi[:, 0], 0, width) - i0).astype(np.int64)
    ny = (np.clip(hi[:, 1], 0, height) - j0).astype(np.int64)
    # group cells of similar box size so padding stays small
    order = np.lexsort((ny, nx))
    out_cell, out_pix, out_area = [], [], []
    start = 0
    while start < len(order):
        bx, by = nx[order[start]], ny[order[start]]
        stop = start + 1
        while stop < len(order):
            cx, cy = max(bx, nx[order[stop]]), max(by, ny[order[stop]])
            if (stop - start + 1) * kmax * (cx + 1) * (cy + 1) > CHUNK_ELEMENTS:
                break
            bx, by, stop = cx, cy, stop + 1
        idx = order[start:stop]
        start = stop
        if bx == 0 or by == 0:
            continue
        verts = np.empty((len(idx), kmax, 2))
        for r, c in enumerate(idx):
            p = polys[c] - (i0[c], j0[c])
            verts[r, :len(p)] = p
            verts[r, len(p):] = p[-1]  # zero-length edges contribute nothing
        nxt = np.roll(verts, -1, axis=1)
        e = lambda a: a[:, :, None, None]  # noqa: E731
        X = np.arange(bx + 1, dtype=float)[None, None, :, None]
        Y = np.arange(by + 1, dtype=float)[None, None, None, :]
        F = -_edge_terms(e(verts[..., 0]), e(verts[..., 1]), e(nxt[..., 0]), e(nxt[..., 1]), X, Y)
        area = F[:, 1:, 1:] - F[:, :-1, 1:] - F[:, 1:, :-1] + F[:, :-1, :-1]  # (C, bx, by)
        ii = np.arange(bx)[None, :, None]
        jj = np.arange(by)[None, None, :]
        inside = (ii < nx[idx][:, None, None]) & (jj < ny[idx][:, None, None]) & (area > MIN_AREA)
        r, a, b = np.nonzero(inside)
        out_cell.append(idx[r])
        out_pix.append((j0[idx][r] + b) * width + i0[idx][r] + a)
        out_area.append(area[r, a, b])
    cell = np.concatenate(out_cell) if out_cell else np.zeros(0, np.int64)
    pix = np.concatenate(out_pix) if out_pix else np.zeros(0, np.int64)
    area = np.concatenate(out_area) if out_area else np.zeros(0)
    s = np.lexsort((pix, cell))
    return cell[s], pix[s], area[s]
