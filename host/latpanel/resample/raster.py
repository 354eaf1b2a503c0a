"""Rasterization by change of basis (paper section 4.2.2).

The cell centres of a panel are the points c0 + a*b1 + b*b2 of one lattice (modules tile it), with
(b1, b2) the reduced basis of layout.lattice. A primitive given in panel mm is mapped into the (a, b)
coordinates of that basis, rasterized there on the integer grid and mapped back to cells: a cell is
lit when its lattice point (the cell centre) lies inside the primitive, boundary included. Later
shapes paint over earlier ones; unlit cells are black.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..layout import geometry


def _lattice_frame(layout):
    """(origin mm, 2x2 matrix mm -> basis coords, {(a, b): cell})."""
    (b1, b2) = layout.lattice.basis
    n = layout.cells
    w, h = layout.size_mm
    cs = geometry.centres(layout)
    c0 = cs[0]
    det = b1[0] * b2[1] - b1[1] * b2[0]
    index = {}
    for k, (x, y) in enumerate(cs):
        dx, dy = x - c0[0], y - c0[1]
        a = Fraction(dx * b2[1] - dy * b2[0], det)
        b = Fraction(b1[0] * dy - b1[1] * dx, det)
        assert a.denominator == 1 and b.denominator == 1, "cell centres are not one lattice"
        index[(int(a), int(b))] = k
    scale = np.diag([n / w, n / h])  # mm -> lattice units
    basis = np.array([[b1[0], b2[0]], [b1[1], b2[1]]], float)
    to_ab = np.linalg.inv(basis) @ scale
    origin = np.array([float(c0[0]) * w / n, float(c0[1]) * h / n])
    return origin, to_ab, index


def _inside(kind, params, p):
    """Point-in-primitive for points p (m, 2) in any affine frame (params already in that frame)."""
    if kind == "triangle":
        a, b, c = params
        def side(u, v):
            return (v[0] - u[0]) * (p[:, 1] - u[1]) - (v[1] - u[1]) * (p[:, 0] - u[0])
        s1, s2, s3 = side(a, b), side(b, c), side(c, a)
        return ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    if kind == "quad":  # convex, counter-clockwise or clockwise
        q = params
        s = [(q[(i + 1) % 4][0] - q[i][0]) * (p[:, 1] - q[i][1]) - (q[(i + 1) % 4][1] - q[i][1]) * (p[:, 0] - q[i][0])
             for i in range(4)]
        return np.all([x >= 0 for x in s], axis=0) | np.all([x <= 0 for x in s], axis=0)
    if kind == "ellipse":  # {p : (p - c)^T Q (p - c) <= 1}
        c, Q = params
        d = p - c
        return np.einsum("mi,ij,mj->m", d, Q, d) <= 1.0
    raise ValueError(kind)


def line_quad(p0, p1, width):
    """The rectangle of a line of the given width around the segment p0-p1 (flat ends)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    length = np.hypot(*d)
    nrm = np.array([-d[1], d[0]]) / length * (width / 2) if length else np.array([0.0, width / 2])
    return [p0 + nrm, p1 + nrm, p1 - nrm, p0 - nrm]


def primitive_mm(shape):
    """(kind, params) of a shape in panel mm, for the point tests."""
    kind = shape[0]
    if kind == "line":
        _, p0, p1, width, _ = shape
        return "quad", [np.asarray(q, float) for q in line_quad(p0, p1, width)]
    if kind == "triangle":
        return "triangle", [np.asarray(q, float) for q in shape[1:4]]
    if kind == "circle":
        _, c, r, _ = shape
        return "ellipse", (np.asarray(c, float), np.eye(2) / (r * r))
    raise ValueError(f"unknown shape {kind!r}")


def _lit(layout, shapes, frame=None):
    origin, to_ab, index = frame or _lattice_frame(layout)
    keys = np.array(list(index.keys()))
    cells = np.array(list(index.values()))
    lo, hi = keys.min(axis=0), keys.max(axis=0)
    grid = np.full((hi[0] - lo[0] + 1, hi[1] - lo[1] + 1), -1, np.int64)
    grid[keys[:, 0] - lo[0], keys[:, 1] - lo[1]] = cells
    out = []
    for shape in shapes:
        kind, params = primitive_mm(shape)
        if kind == "ellipse":
            c, Q = params
            inv = np.linalg.inv(to_ab)
            params_ab = (to_ab @ (c - origin), inv.T @ Q @ inv)
            # bounding box of the ellipse in (a, b): half-widths sqrt(diag(Q^-1))
            half = np.sqrt(np.diag(np.linalg.inv(params_ab[1])))
            box = np.stack([params_ab[0] - half, params_ab[0] + half])
        else:
            params_ab = [to_ab @ (q - origin) for q in params]
            box = np.stack([np.min(params_ab, axis=0), np.max(params_ab, axis=0)])
        # the integer grid points of the box, inside the panel's index range
        a0, b0 = np.maximum(np.floor(box[0]).astype(int), lo)
        a1, b1 = np.minimum(np.ceil(box[1]).astype(int), hi)
        if a1 < a0 or b1 < b0:
            out.append(np.zeros(0, np.int64))
            continue
        A, B = np.meshgrid(np.arange(a0, a1 + 1), np.arange(b0, b1 + 1), indexing="ij")
        pts = np.stack([A.ravel(), B.ravel()], axis=1).astype(float)
        hit = _inside(kind, params_ab, pts)
        ids = grid[A.ravel()[hit] - lo[0], B.ravel()[hit] - lo[1]]
        out.append(ids[ids >= 0])
    return out


def rasterize(layout, shapes) -> np.ndarray:
    """(cells, 3) uint8 colours, logical cell order: every shape's cells in its rgb colour."""
    colours = np.zeros((layout.cells_total, 3), np.uint8)
    for shape, ids in zip(shapes, _lit(layout, shapes)):
        colours[ids] = shape[-1]
    return colours


# --- the paper's Fig. 15: a triangle and a circle on L(576, 155)

FIG15_SIZE_MM = 100.0
FIG15_SHAPES = [("triangle", (8.0, 10.0), (46.0, 18.0), (20.0, 88.0), (200, 40, 40)),
                ("circle", (72.0, 50.0), 22.0, (40, 90, 200))]


def fig15_layout():
    """A one-module, 576-cell square layout in memory (576 is not a power of two: not a file)."""
    from ..lattice import Rank1Lattice
    from ..layout.model import Layout

    shift = Rank1Lattice(576, (1, 155)).centred_shift()
    doc = {"name": "fig15", "module": {"cells": 576, "size_mm": [FIG15_SIZE_MM, FIG15_SIZE_MM],
                                       "lattice": {"g": [1, 155], "shift": [float(s) for s in shift],
                                                   "family": "korobov"}},
           "modules": {"grid": [1, 1], "addressing": "chain", "order": "rows"}}
    return Layout(doc, "<fig15>")


def fig15_cells() -> np.ndarray:
    layout = fig15_layout()
    return rasterize(layout, FIG15_SHAPES)


def draw_shapes(layout, shapes, path, scale: float = 8.0) -> np.ndarray:
    """Rasterize shapes onto the layout's cells and draw them to a PNG (cells filled in the shapes'
    colours, the shapes outlined on top); returns the cell colours."""
    from ..canvas import Canvas

    colours = rasterize(layout, shapes)
    w, h = layout.panel_mm
    canvas = Canvas(0, 0, w, h, scale, margin_px=20, background=(255, 255, 255))
    mm = np.array(layout.size_mm) / layout.cells
    for poly, col in zip(geometry.cells(layout), colours):
        pts = np.array([[float(x), float(y)] for x, y in poly]) * mm
        fill = tuple(int(c) for c in col) if col.any() else (235, 238, 242)
        canvas.polygon(pts, fill=fill, outline=(120, 130, 150))
    for shape in shapes:
        if shape[0] == "circle":
            canvas.circle(shape[1], shape[2], (0, 0, 0), 2)
        elif shape[0] == "triangle":
            canvas.polygon(list(shape[1:4]), outline=(0, 0, 0), width=2)
        else:
            canvas.line(shape[1], shape[2], (0, 0, 0), 1)
    canvas.save(path)
    return colours


def draw_fig15(path) -> np.ndarray:
    """Draw Fig. 15 (a triangle and a circle on L(576, 155)) to a PNG; returns the cell colours."""
    return draw_shapes(fig15_layout(), FIG15_SHAPES, path)


def main(argv=None) -> int:
    """Arguments OUT_DIR LAYOUT...: Fig. 15, and a triangle, a circle and a line drawn on each layout,
    as PNGs (`make demo` runs it)."""
    import sys
    from pathlib import Path

    from ..layout.load import load_layout

    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0])
    out.mkdir(parents=True, exist_ok=True)
    draw_fig15(out / "fig15-L576-155.png")
    for path in args[1:]:
        layout = load_layout(path)
        w, h = layout.panel_mm
        shapes = [("triangle", (0.1 * w, 0.15 * h), (0.45 * w, 0.2 * h), (0.25 * w, 0.85 * h), (220, 40, 40)),
                  ("circle", (0.7 * w, 0.6 * h), 0.22 * min(w, h), (40, 90, 220)),
                  # a line as wide as the cell spacing lights a connected run of cells
                  ("line", (0.05 * w, 0.95 * h), (0.95 * w, 0.05 * h), layout.min_dist_mm, (30, 160, 60))]
        draw_shapes(layout, shapes, out / f"raster-{layout.name}.png", scale=3.0)
    return 0

