"""The area operator of one picture geometry: which source pixels each cell covers, and how much.

AreaOperator is what coverage.c builds, the kernel applies and the cache (cache.py) stores: pixels a
cell covers completely as runs (cell, first pixel, length) with area 1, the pixels it covers partly
as (cell, pixel, area) (pixel = v * width + u, areas in source pixels), and each cell's whole polygon
area. build() makes it from the cells' float vertices in source pixels, runs and partial pixels in
ascending pixel order, the order the kernel reads a frame in (so neither the kernel nor a load from
the cache sorts anything); expanded() lists every (cell, pixel, area) by cell then pixel, as
coverage.coverage, the numpy reference, does; problem() checks one read from a file before the
kernel indexes a frame with it.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from .native import MAX_POLYGON_VERTICES, library

INDEX_ARRAYS = ("run_cell", "run_pix", "run_len", "part_cell", "part_pix")
FLOAT_ARRAYS = ("cell_area_px", "part_area")


def check_source_size(width: int, height: int) -> None:
    if width * height * 3 >= 2 ** 31:  # pixel indexes (and their byte offsets) are 32-bit
        raise ValueError(f"source size {width} x {height} is too large for the kernel")


@dataclass(frozen=True)
class AreaOperator:
    width: int
    height: int
    cell_area_px: np.ndarray  # (cells,) float64
    run_cell: np.ndarray  # int32, and so on for every array but the areas
    run_pix: np.ndarray
    run_len: np.ndarray
    part_cell: np.ndarray
    part_pix: np.ndarray
    part_area: np.ndarray  # float64

    @property
    def cells(self) -> int:
        return len(self.cell_area_px)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in INDEX_ARRAYS + FLOAT_ARRAYS}

    def expanded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cell, pixel, area) of every nonzero share, sorted by cell then pixel."""
        lengths = self.run_len.astype(np.int64)
        first = np.repeat(np.cumsum(lengths) - lengths, lengths)
        run_pix = np.repeat(self.run_pix.astype(np.int64), lengths) + np.arange(int(lengths.sum())) - first
        cell = np.concatenate([np.repeat(self.run_cell.astype(np.int64), lengths), self.part_cell.astype(np.int64)])
        pix = np.concatenate([run_pix, self.part_pix.astype(np.int64)])
        area = np.concatenate([np.ones(len(run_pix)), self.part_area])
        order = np.lexsort((pix, cell))
        return cell[order], pix[order], area[order]

    def problem(self, cells: int) -> str | None:
        """Why this operator is unusable for `cells` cells and its source size, or None (for one
        read from a file: every index the kernel will follow is inside the frame and the cells)."""
        a = self.arrays()
        if any(a[k].dtype != np.int32 or a[k].ndim != 1 for k in INDEX_ARRAYS):
            return "index arrays are not 1-D int32"
        if any(a[k].dtype != np.float64 or a[k].ndim != 1 for k in FLOAT_ARRAYS):
            return "area arrays are not 1-D float64"
        if not len(self.run_cell) == len(self.run_pix) == len(self.run_len):
            return "run arrays differ in length"
        if not len(self.part_cell) == len(self.part_pix) == len(self.part_area):
            return "partial-pixel arrays differ in length"
        if self.cells != cells:
            return f"{self.cells} cells, not {cells}"
        w, h = self.width, self.height
        if w < 1 or h < 1 or w * h * 3 >= 2 ** 31:
            return f"source size {w} x {h}"
        ok = True
        for c in (self.run_cell, self.part_cell):
            ok &= bool(len(c) == 0 or (c.min() >= 0 and c.max() < cells))
        if len(self.run_pix):
            start, length = self.run_pix.astype(np.int64), self.run_len.astype(np.int64)
            ok &= bool(start.min() >= 0 and length.min() >= 1 and (start % w + length).max() <= w
                       and (start + length).max() <= w * h)
        if len(self.part_pix):
            ok &= bool(self.part_pix.min() >= 0 and self.part_pix.max() < w * h)
        ok &= bool(np.isfinite(self.cell_area_px).all() and (self.cell_area_px >= 0).all()
                   and np.isfinite(self.part_area).all())
        return None if ok else "an index or area is out of range"


def polygon_areas(xy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Absolute shoelace area of every polygon xy[start[k]:start[k + 1]]."""
    nxt = np.arange(1, len(xy) + 1)
    nxt[start[1:] - 1] = start[:-1]  # each polygon's last vertex joins its first
    x, y = xy[:, 0], xy[:, 1]
    cross = x * y[nxt] - x[nxt] * y
    return np.abs(0.5 * np.add.reduceat(cross, start[:-1]))


def build(xy: np.ndarray, start: np.ndarray, width: int, height: int, room=None) -> AreaOperator:
    """The operator of the convex polygons xy[start[k]:start[k + 1]] (source pixels, (u, v), either
    orientation) over a width x height source, by coverage.c. room: the first (runs, partial
    pixels) capacity instead of the estimate (tests, to exercise growing it)."""
    check_source_size(width, height)
    xy = np.ascontiguousarray(xy, np.float64)
    start = np.ascontiguousarray(start, np.int64)
    cells = len(start) - 1
    counts = np.diff(start)
    if cells and counts.max() > MAX_POLYGON_VERTICES:
        raise ValueError(f"a cell polygon has {counts.max()} vertices (at most {MAX_POLYGON_VERTICES})")
    lib = library()
    # room for every row's run and its partial pixels; grown (and the cells redone) when short
    lo, hi = np.zeros((cells, 2)), np.zeros((cells, 2))
    if cells:
        lo = np.minimum.reduceat(xy, start[:-1])
        hi = np.maximum.reduceat(xy, start[:-1])
    with np.errstate(invalid="ignore"):
        rows = np.nan_to_num(np.clip(np.ceil(hi[:, 1]) - np.floor(lo[:, 1]), 0, height)).sum()
    cap_runs, cap_parts = room or (int(rows) + 16, int(rows * 6) + 4096)
    chunks, first = [], 0
    n_runs, n_parts = ctypes.c_int64(), ctypes.c_int64()
    while first < cells:
        out = {k: np.empty(cap_runs, np.int32) for k in ("run_cell", "run_pix", "run_len")}
        out.update({k: np.empty(cap_parts, np.int32) for k in ("part_cell", "part_pix")})
        out["part_area"] = np.empty(cap_parts, np.float64)
        nxt = lib.lr_coverage(xy.ctypes.data, start.ctypes.data, first, cells, width, height,
                              out["run_cell"].ctypes.data, out["run_pix"].ctypes.data, out["run_len"].ctypes.data,
                              cap_runs, ctypes.byref(n_runs),
                              out["part_cell"].ctypes.data, out["part_pix"].ctypes.data,
                              out["part_area"].ctypes.data, cap_parts, ctypes.byref(n_parts))
        if nxt == first:  # not even one cell fitted: more room
            cap_runs, cap_parts = 2 * cap_runs, 2 * cap_parts
            continue
        nr, npart = n_runs.value, n_parts.value
        chunks.append({k: v[:nr] if k.startswith("run") else v[:npart] for k, v in out.items()})
        first = nxt
    joined = {k: np.concatenate([c[k] for c in chunks]) if chunks else np.zeros(0, dt)
              for k, dt in (("run_cell", np.int32), ("run_pix", np.int32), ("run_len", np.int32),
                            ("part_cell", np.int32), ("part_pix", np.int32), ("part_area", np.float64))}
    # coverage.c writes cell by cell; the kernel reads by pixel
    for prefix, pix in (("run_", joined["run_pix"]), ("part_", joined["part_pix"])):
        order = np.argsort(pix, kind="stable")
        for k in [k for k in joined if k.startswith(prefix)]:
            joined[k] = joined[k][order]
    return AreaOperator(width, height, polygon_areas(xy, start) if cells else np.zeros(0), **joined)
