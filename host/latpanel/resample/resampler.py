"""Resampler: an image onto a panel's cells, by exact Voronoi-cell area averages (or nearest pixel).

The operator (operator.AreaOperator: the area of every cell's polygon over every source pixel) is
built once by coverage.c from geometry.cell_vertices, or read from an OperatorCache (cache.py) when
one is given and holds it. Each frame goes through the C kernel (native.py, kernel.c: sRGB decode and
weighted accumulation in one pass over the frame). apply_reference, the numpy reference the kernel is
tested against, applies it in two exact parts: pixels a cell covers completely (weight 1) form one
run per cell and pixel row, summed from per-strip integral images (cv2.integral, strips of STRIP
rows keep float32 sums accurate); the pixels a cell covers partly are gathered and weighted (a
batched matrix-vector product). The sum over the cell's whole polygon area gives the average; in
contain mode the part of a cell outside the picture adds nothing, i.e. counts as black. With
linear=True the pixels are decoded from sRGB first and the average is encoded back.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..layout import geometry
from . import srgb
from . import operator as area_operator
from .fit import apply, panel_to_source
from .native import Kernel

STRIP = 16  # rows per integral-image strip
FULL = 1 - 1e-9  # a share this close to one pixel is a full pixel

Operator = namedtuple("Operator", "indptr pixels areas")  # CSR by cell; areas in panel mm^2


def _pad(groups: np.ndarray, values: list[np.ndarray], cells: int, fill) -> list[np.ndarray]:
    """Scatter entries (sorted by group) into (cells, K) arrays, K = largest group, padded with fill."""
    counts = np.bincount(groups, minlength=cells)
    k = max(int(counts.max()) if len(counts) else 0, 1)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    col = np.arange(len(groups)) - starts[groups]
    out = []
    for v, f in zip(values, fill):
        a = np.full((cells, k), f, dtype=v.dtype)
        a[groups, col] = v
        out.append(a)
    return out


class Resampler:
    def __init__(self, layout, src_w: int, src_h: int, fit: str = "contain", rotate: int = 0,
                 mirror: str | None = None, linear: bool = True, mode: str = "area", cache=None):
        """cache: an OperatorCache to read the area operator from and store it in (None: build it)."""
        if mode not in ("area", "nearest"):
            raise ValueError(f"mode {mode!r} is not 'area' or 'nearest'")
        self.layout, self.src_w, self.src_h = layout, int(src_w), int(src_h)
        self.fit, self.rotate, self.mirror, self.linear, self.mode = fit, rotate, mirror, linear, mode
        self.matrix = panel_to_source(layout.panel_mm, self.src_w, self.src_h, fit, rotate, mirror)
        n = layout.cells
        w, h = layout.size_mm
        self._mm_per_unit = np.array([w / n, h / n])
        self._px_area_mm2 = 1.0 / abs(np.linalg.det(self.matrix[:2, :2]))
        self.cells = layout.cells_total
        self._reference = None
        if mode == "nearest":
            d, nums = geometry.centre_numerators(layout)
            c = np.array([[x / d, y / d] for x, y in nums]) * self._mm_per_unit
            uv = np.floor(apply(self.matrix, c)).astype(np.int64)
            self._inside = (uv[:, 0] >= 0) & (uv[:, 0] < self.src_w) & (uv[:, 1] >= 0) & (uv[:, 1] < self.src_h)
            self._nearest = np.where(self._inside, uv[:, 1] * self.src_w + uv[:, 0], 0)
            return
        area_operator.check_source_size(self.src_w, self.src_h)
        key = cache.key(layout, self.src_w, self.src_h, fit, rotate, mirror, mode) if cache else None
        op = cache.load(key, self.cells) if cache else None
        if op is None:
            op = self._build_operator()
            if cache:
                cache.store(key, op)
        self._op = op
        self.cell_area_px = op.cell_area_px
        self._kernel = Kernel(op, linear)

    def _build_operator(self) -> area_operator.AreaOperator:
        xy, start = geometry.cell_vertices(self.layout)
        return area_operator.build(apply(self.matrix, xy * self._mm_per_unit), start, self.src_w, self.src_h)

    @property
    def operator(self) -> Operator:
        """The sparse operator in CSR form: for cell c, pixels[indptr[c]:indptr[c+1]] (v * w + u) and
        the area in mm^2 of the cell's polygon over each."""
        if self.mode != "area":
            raise ValueError("a nearest-mode Resampler has no area operator")
        cell, pix, area = self._op.expanded()
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=self.cells))])
        return Operator(indptr, pix, area * self._px_area_mm2)

    def _reference_tables(self):
        """The integral-image run indexes and partial-pixel gathers apply_reference uses (made on
        first use: streaming never needs them)."""
        if self._reference is not None:
            return self._reference
        cell, pix, area = self._op.expanded()
        W = self.src_w
        full = area >= FULL
        # runs of full pixels: consecutive pixels of one cell in one row
        fc, fp = cell[full], pix[full]
        brk = np.ones(len(fp), bool)
        brk[1:] = (fc[1:] != fc[:-1]) | (fp[1:] != fp[:-1] + 1) | (fp[1:] // W != fp[:-1] // W)
        starts = np.flatnonzero(brk)
        ends = np.append(starts[1:], len(fp)) if len(starts) else starts  # no full pixel: no runs
        rc, row = fc[starts], fp[starts] // W
        a, b = fp[starts] % W, fp[ends - 1] % W + 1
        strip, local = row // STRIP, row % STRIP
        base = strip * (STRIP + 1) * (W + 1)
        top, bot = base + local * (W + 1), base + (local + 1) * (W + 1)
        # sum = I[bot, b] - I[top, b] - I[bot, a] + I[top, a]; padding indexes 0 in all four
        runs = _pad(rc, [bot + b, top + b, bot + a, top + a], self.cells, [0, 0, 0, 0])
        pc, pp, pa = cell[~full], pix[~full], area[~full]
        part_pix, part_w = _pad(pc, [pp, pa.astype(np.float32)], self.cells, [0, 0.0])
        self._reference = (runs, part_pix, part_w[:, None, :], -(-self.src_h // STRIP))
        return self._reference

    def _check(self, image) -> np.ndarray:
        image = np.asarray(image)
        if image.shape != (self.src_h, self.src_w, 3) or image.dtype != np.uint8:
            raise ValueError(f"image must be ({self.src_h}, {self.src_w}, 3) uint8, not "
                             f"{image.shape} {image.dtype}")
        return image

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """(cells, 3) uint8: the frame through the C kernel (native.py), or the nearest pixels."""
        image = self._check(image)
        if self.mode == "nearest":
            out = image.reshape(-1, 3)[self._nearest]
            out[~self._inside] = 0
            return out
        return self._kernel(np.ascontiguousarray(image))

    def apply_reference(self, image: np.ndarray) -> np.ndarray:
        """The same in numpy/OpenCV (integral images for full runs, gathers for partial pixels):
        the reference the kernel is tested against."""
        image = self._check(image)
        if self.mode == "nearest":
            return self(image)
        import cv2

        runs, part_pix, part_w, strips = self._reference_tables()
        if self.linear:
            src = cv2.LUT(image, srgb.DECODE_LUT)
            integ = np.zeros((strips, STRIP + 1, self.src_w + 1, 3), np.float32)
            sdepth = cv2.CV_32F
        else:
            src = image
            integ = np.zeros((strips, STRIP + 1, self.src_w + 1, 3), np.int32)
            sdepth = cv2.CV_32S
        for s in range(strips):
            part = src[s * STRIP:(s + 1) * STRIP]
            if len(part) == STRIP:
                cv2.integral(part, integ[s], sdepth)
            else:
                integ[s, :len(part) + 1] = cv2.integral(part, sdepth=sdepth)
        flat = integ.reshape(-1, 3)
        i0, i1, i2, i3 = runs
        runs = (flat[i0] - flat[i1]) - (flat[i2] - flat[i3])  # (cells, K, 3)
        total = runs.sum(axis=1, dtype=np.float64)
        px = src.reshape(-1, 3)[part_pix]  # (cells, K, 3)
        total += np.matmul(part_w, px.astype(np.float32, copy=False))[:, 0, :]
        mean = total / self.cell_area_px[:, None]
        if self.linear:
            return srgb.encode8(mean)
        return np.rint(np.clip(mean, 0, 255)).astype(np.uint8)
