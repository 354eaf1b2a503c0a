"""An analytic scene box-filtered over a panel's Voronoi cells by the cells' own lattice, refined.

The LEDs of a panel are the points of one lattice Λ: the module's rank-1 lattice L(n, g) with its
shift, tiled over the modules (paper section 4.2.1: rank-1 lattices tile seamlessly), and each cell
is the Voronoi cell of its LED (section 3.1, Fig. 5), clipped to the panel along its edge
(latpanel.layout.geometry). (1/k)Λ is a superlattice of Λ of index k², so it has exactly k² points
in every fundamental domain of Λ, e.g. the Voronoi cell V0 of the origin with its boundary shared
out. Those points Q are the same offsets for every cell: LED p's samples are p + Q, and its value
is the mean of the scene over them: the cell's box filter (its area average, what the resampler
computes from a raster) by a lattice rule over the cell, the paper's integro-approximation with the
display's own lattice. For a Lipschitz scene its error is of the order of L r / k, r / k the
covering radius of the refined lattice (Theorem 1's bound, for a cell instead of the torus). Over
the whole panel the samples are one lattice, (1/k)Λ + LED shift + δ, and each of its points in the
panel counts once: in the cell of its nearest LED.

Boundaries: a sample as near to m LEDs (on the boundary of their cells) is in each of the m cells
with the share 1 / m, so that it counts once in all, V0 stays centrally symmetric and no rule needs
to prefer one cell (a half-open cell would take only one of each pair of boundary points ±q and
move Q's mean off the centre). To have none, the refined lattice is translated by δ = t / (2k),
t the first of 0, b1 + b2, b1, b2 (the reduced basis) that puts no sample on a cell's boundary
(with δ = 0 and an even k the midpoints b/2 of the Voronoi-relevant vectors are samples on it):
then Q is exactly k² points of share 1. Since 2δ ∈ (1/k)Λ the sample lattice is symmetric about
every LED either way, so the mean of a linear function over an interior cell is its value at the
LED, the cell's centroid (the paper likewise centres its per-pixel lattices, Fig. 7). Some lattices
have samples on the boundary for every such t (square16 of the tests, basis (4, 0), (1, 4), for
odd k >= 5); the translate with the fewest is taken, and Q holds more than k² points whose shares
add up to k².

Nearness is Euclidean in mm, the lattice's weighted norm W^2 x^2 + H^2 y^2 in lattice units, and
every decision is exact integer arithmetic: sample positions are integer numerators over one
denominator `den` in lattice units (1 unit = W/n mm across, H/n mm up).

Edge cells: the cells are those of the LEDs that exist, cut to the panel (as in geometry), so an
edge cell keeps its own samples that lie in the panel and gains those whose nearest lattice point
is on a module that is not there. Its samples' shares add up to about k² times its area over an
interior cell's, not exactly (they do not fill a fundamental domain of Λ), and its value is the
share-weighted mean over them: a constant stays exact, the mean approximates the average over the
clipped polygon (what the resampler divides by), a linear function is no longer exactly its
centroid (the set is not symmetric), and the error falls more slowly with k (a band one sample
spacing wide along the edge is not matched).

The offsets and the edge cells' samples are built once per (layout, k) (CellSamples, like a mapper
table) and kept on disk (samples_cache.py); a pattern is then one scene evaluation per sample (a
boundary sample once per cell it is in): by the C kernel resample/scene_means.c for the two scenes
below (PanelScene, native_means), or by numpy for any vectorised function (means, the reference),
over all cells at once in chunks of CHUNK_SAMPLES samples to bound memory.
"""
from __future__ import annotations

import math
from fractions import Fraction
from math import isqrt

import numpy as np

from ..layout import geometry
from ..layout.points import exact_points
from ..resample import srgb
from ..resample.fit import panel_to_source
from . import scenes

CHUNK_SAMPLES = 1 << 20  # samples per evaluation pass: each float64 temporary is then 8 MB
# The zone plate used to be drawn as a RASTER x RASTER picture over its unit square (and area-
# resampled): its Nyquist limit, RASTER / 2 = 1024 cycles per side, is 1.42 times the zone plate's
# highest frequency, 1600 * 2 sqrt(2) / (2 pi) = 720 cycles per side (at the far corner).
# default_k matches that limit, so the refined lattice resolves Z2 as well as that raster did.
RASTER = 2048
_INT64_SAFE = 2 ** 62  # every product the exact geometry forms stays below this


def default_k(layout) -> int:
    """The smallest k whose sample lattice (1/k)Λ resolves as fine detail as a RASTER x RASTER
    raster over the square of the panel's shorter side (where the zone plate is shown).

    In two dimensions the dual of a lattice is the lattice turned by 90 degrees and scaled by one
    over its cell area A, so its shortest vector is d / A (d the minimum distance) and the Nyquist
    radius of (1/k)Λ, half the dual's shortest vector, is k d / (2 A) cycles per mm. Requiring it to
    be at least RASTER / 2 cycles per side s gives k >= RASTER A / (s d). Matching the old raster
    costs about as many samples as it had pixels (~3.9M over each square of the shorter side,
    whatever the cell count: k = 62 on quad1024, 124 on hex256); k = 8 (64 samples a cell) would
    put the Nyquist radius at 133 cycles per side on quad1024, far below the 720 the zone plate
    reaches, and its rings would alias (by up to 80 of 255 on quad1024, against k = 125).
    """
    w, h = layout.size_mm
    area = w * h / layout.cells
    side = min(layout.panel_mm)
    return max(1, math.ceil(RASTER * area / (side * layout.min_dist_mm)))


def _weighted(aspect, dx, dy):
    # squared distance in lattice units: proportional to mm squared, exact on integers
    return aspect.w2 * dx * dx + aspect.h2 * dy * dy


def _closed_cell(w: np.ndarray, basis, aspect, r2: Fraction, scale: int):
    """Points w / scale (integer (N, 2) numerators, lattice units) moved into the closed cell V0:
    (w - scale λ for every nearest lattice vector λ, share) with share 1 / (the number of nearest),
    so that a point on the boundary appears once for each cell it borders and its shares add up
    to 1."""
    b1, b2 = np.array(basis[0], np.int64), np.array(basis[1], np.int64)
    q1, q2 = aspect.q(basis[0]), aspect.q(basis[1])
    # the window below relies on a Lagrange-reduced basis
    assert 2 * abs(aspect.dot(basis[0], basis[1])) <= q1 <= q2
    det = int(b1[0] * b2[1] - b1[1] * b2[0])
    den = scale * det
    c1 = b2[1] * w[:, 0] - b2[0] * w[:, 1]  # basis coordinates times den (Cramer)
    c2 = b1[0] * w[:, 1] - b1[1] * w[:, 0]
    if den < 0:
        c1, c2, den = -c1, -c2, -den
    f1, f2 = c1 // den, c2 // den  # into the basis parallelogram [0, 1)^2
    w = w - scale * (f1[:, None] * b1 + f2[:, None] * b2)
    # every nearest point is within the covering radius r, and for a reduced basis
    # |m1 b1 + m2 b2|^2 >= (m1^2 |b1|^2 + m2^2 |b2|^2) / 2 for real m, so the coefficients of a
    # nearest point differ from the parallelogram's by at most sqrt(2 r^2 / |b_i|^2)
    m1, m2 = isqrt(math.floor(2 * r2 / q1)) + 1, isqrt(math.floor(2 * r2 / q2)) + 1
    lam = np.array([i * b1 + j * b2 for i in range(-m1, m1 + 2) for j in range(-m2, m2 + 2)], np.int64)
    if 4 * max(aspect.q(tuple(int(c) for c in v)) for v in lam) * scale * scale >= _INT64_SAFE:
        raise ValueError(f"a refinement of {scale // 2} is too fine for exact int64 geometry")
    pts, shares = [], []
    per = max(1, CHUNK_SAMPLES // len(lam))  # bounds the (points, candidates) arrays
    for s in range(0, len(w), per):
        c = w[s:s + per]
        dist = _weighted(aspect, c[:, None, 0] - scale * lam[None, :, 0], c[:, None, 1] - scale * lam[None, :, 1])
        best = dist.min(axis=1)
        # a nearest point lies within the covering radius, or the window was too small
        assert int(best.max()) * r2.denominator <= r2.numerator * scale * scale
        hit = dist == best[:, None]
        row, col = np.nonzero(hit)
        pts.append(c[row] - scale * lam[col])
        shares.append(1.0 / hit.sum(axis=1)[row])
    return np.concatenate(pts), np.concatenate(shares)


class CellSamples:
    """The sample points of every cell of `layout` for refinement k (see the module's text).

    Positions are integer numerators over `den` in lattice units. `offsets` (m, 2) with `shares`
    (m,): Q and each point's share (1 but on a cell's boundary), the same for every regular cell
    (a cell whose samples are exactly its own, all in the panel, with the shares of Q; m = k² when
    no sample lies on a boundary); `centres` (cells, 2): the LEDs; `regular` (cells,) bool. The
    other cells, `edge_cells`, have their own samples where `edge_mask` (edge cells, m) is set,
    with the shares of Q, and the samples listed one by one in `foreign` (F, 2) with
    `foreign_shares` and `foreign_cells` (those of missing LEDs, given to the nearest LEDs there
    are). `delta` is δ times den.

    CellSamples(layout, k) builds them (about 30 to 80 ms for the shipped layouts); `stored`, the
    arrays() of an earlier build (samples_cache.py), skips that.
    """

    STORED = ("den", "panel", "delta", "offsets", "shares", "centres", "regular", "edge_cells",
              "edge_mask", "foreign", "foreign_shares", "foreign_cells")

    def __init__(self, layout, k: int, stored: dict | None = None) -> None:
        k = int(k)
        if k < 1:
            raise ValueError(f"k = {k}: the refinement must be at least 1")
        self.layout, self.k = layout, k
        if stored is None:
            self._build(layout, k)
        else:
            self.den = int(stored["den"])
            self.panel = tuple(int(v) for v in stored["panel"])
            self.delta = tuple(int(v) for v in stored["delta"])
            for name in self.STORED[3:]:
                setattr(self, name, stored[name])
        # --- floats in mm for the evaluations
        w, h = layout.size_mm
        n, den = layout.cells, self.den
        self._mm = np.array([w / (n * den), h / (n * den)])
        self.offsets_mm = self.offsets * self._mm
        self.centres_mm = self.centres * self._mm
        self.foreign_mm = self.foreign * self._mm
        self._native = None  # the arrays in the C kernel's types, made on first use

    def arrays(self) -> dict:
        """What CellSamples(layout, k, stored) needs, as numpy arrays (to be stored)."""
        out = {name: getattr(self, name) for name in self.STORED[3:]}
        out.update(den=np.array(self.den, np.int64), panel=np.array(self.panel, np.int64),
                   delta=np.array(self.delta, np.int64))
        return out

    def _build(self, layout, k: int) -> None:
        lat = layout.lattice
        aspect, basis, r2 = lat.aspect, lat.basis, lat.covering_radius2
        n = layout.cells
        d, nums = geometry.centre_numerators(layout)
        scale = 2 * k  # the sample lattice's points are (2u + t) / (2k), u in Λ, t in the basis
        self.den = den = scale * d
        cols, rows = layout.grid
        self.panel = (cols * n * den, rows * n * den)  # the panel [0, X) x [0, Y), numerators
        # the largest integers formed outside the distance checks: coordinates a module beyond
        # the panel, and the keys x * n d + y of the LEDs' positions in a module (_led_index)
        if 2 * max(self.panel) + 2 * n * den >= _INT64_SAFE or (n * d) ** 2 >= _INT64_SAFE:
            raise ValueError(f"k = {k} is too fine for exact int64 geometry on {layout.name}")

        # --- Q: coset representatives u = a b1 + b b2 (0 <= a, b < k) of (1/k)Λ / Λ, moved into V0;
        # the first translate with no point on the boundary (k² points), else the one with fewest
        a, b = (g.ravel() for g in np.meshgrid(np.arange(k), np.arange(k), indexing="ij"))
        b1, b2 = np.array(basis[0], np.int64), np.array(basis[1], np.int64)
        u2 = 2 * (a[:, None] * b1 + b[:, None] * b2)
        translates = ((0, 0), tuple(b1 + b2), tuple(b1), tuple(b2))
        # with an even k, δ = 0 puts the midpoints b/2 of the Voronoi-relevant vectors on the
        # boundary: try it last (the choice stays the first of the order above that has none)
        order = (1, 2, 3, 0) if k % 2 == 0 else (0, 1, 2, 3)
        best = None
        for i in order:
            q, share = _closed_cell(u2 + np.array(translates[i], np.int64), basis, aspect, r2, scale)
            if len(q) == k * k:
                best = (i, q, share)
                break
            if best is None or (len(q), i) < (len(best[1]), best[0]):
                best = (i, q, share)
        i, q, share = best
        t = translates[i]
        self.delta = tuple(int(v) * d for v in t)
        self.offsets, self.shares = q * d, share  # offsets: lattice units over den
        self.centres = np.array(nums, np.int64) * scale
        cells = len(self.centres)

        # --- the cells near the panel's edge
        cut, groups = self._near_edge(layout, scale)
        f_pos, f_share, led = self._nearest_leds(layout, groups)
        moved = self._led_index(layout, led, d, scale)
        irregular = np.zeros(cells, bool)
        irregular[cut] = True
        irregular[moved] = True
        self.regular = ~irregular
        # their own samples inside the panel with the shares of Q (a mask over Q per edge cell), and
        # the shares of the samples whose nearest lattice point is missing, passed on to their
        # nearest LEDs that exist (listed one by one)
        irr = np.flatnonzero(irregular)
        self.edge_cells = irr
        self.edge_mask = self._inside(self.centres[irr, None, :] + self.offsets[None])
        # a cell with no sample at all (possible only for a tiny k and a cell cut thin by the
        # edge) is sampled at its LED, so that it still shows the scene there
        count = np.zeros(cells, np.int64)
        count[irr] = self.edge_mask.sum(axis=1)
        count += np.bincount(moved, minlength=cells)
        empty = irr[count[irr] == 0]
        self.foreign_cells = np.concatenate([moved, empty])
        self.foreign = np.concatenate([f_pos, self.centres[empty]])
        self.foreign_shares = np.concatenate([f_share, np.ones(len(empty))])

    def _inside(self, p: np.ndarray) -> np.ndarray:
        X, Y = self.panel
        return (p[..., 0] >= 0) & (p[..., 0] < X) & (p[..., 1] >= 0) & (p[..., 1] < Y)

    def _near_edge(self, layout, scale: int):
        """(cut, groups): the LEDs with a sample outside the panel, and for each lattice point p'
        off the panel whose samples reach into it, (p', those samples, their shares in its cell)."""
        q, shares = self.offsets, self.shares
        lo, hi = q.min(axis=0), q.max(axis=0)
        X, Y = self.panel
        c = self.centres
        # the panel is a rectangle and Q's extremes along each axis are samples, so a cell has a
        # sample outside exactly when its centre plus one of them is outside
        cut = np.flatnonzero((c[:, 0] + lo[0] < 0) | (c[:, 0] + hi[0] >= X) |
                             (c[:, 1] + lo[1] < 0) | (c[:, 1] + hi[1] >= Y))
        # the lattice points on the modules around the panel whose samples reach into it
        n, (cols, rows) = layout.cells, layout.grid
        lat = layout.lattice
        local = np.array(exact_points(n, lat.g, lat.shift)[1], np.int64) * scale
        side = n * self.den
        mx = -(-int(max(-lo[0], hi[0])) // side)
        my = -(-int(max(-lo[1], hi[1])) // side)
        # Q sorted along each axis: a point off the panel on one side has its samples inside among
        # the offsets beyond one bound on that axis, a slice; only that slice is tested
        by_x, by_y = np.argsort(q[:, 0], kind="stable"), np.argsort(q[:, 1], kind="stable")
        qx, qy = q[by_x, 0], q[by_y, 1]
        groups = []
        for cc in range(-mx, cols + mx):
            for rr in range(-my, rows + my):
                if 0 <= cc < cols and 0 <= rr < rows:
                    continue
                g = local + np.array([cc * side, rr * side])
                g = g[(g[:, 0] + hi[0] >= 0) & (g[:, 0] + lo[0] < X) & (g[:, 1] + hi[1] >= 0) & (g[:, 1] + lo[1] < Y)]
                for gx, gy in g.tolist():
                    if gx < 0 or gx >= X:  # 0 <= gx + o < X
                        sel = by_x[np.searchsorted(qx, -gx, "left"):np.searchsorted(qx, X - gx, "left")]
                    else:  # then gy < 0 or gy >= Y
                        sel = by_y[np.searchsorted(qy, -gy, "left"):np.searchsorted(qy, Y - gy, "left")]
                    p = q[sel] + np.array([gx, gy])
                    ok = self._inside(p)
                    if ok.any():
                        groups.append(((gx, gy), p[ok], shares[sel[ok]]))
        return cut, groups

    def _led_index(self, layout, pos: np.ndarray, d: int, scale: int) -> np.ndarray:
        """Logical index of the LED at each position (numerators over den, on the panel)."""
        n, lat = layout.cells, layout.lattice
        _, local = exact_points(n, lat.g, lat.shift)
        side = n * d
        keys = np.array([x * side + y for x, y in local], np.int64)
        order = np.argsort(keys)
        p = pos // scale
        col, row = p[:, 0] // side, p[:, 1] // side
        lk = (p[:, 0] - col * side) * side + (p[:, 1] - row * side)
        i = order[np.searchsorted(keys[order], lk)]
        assert np.array_equal(keys[i], lk)  # every position given is an LED
        place = np.empty(layout.grid, np.int64)
        for m, (c, r) in enumerate(layout.order):
            place[c, r] = m
        return place[col, row] * n + i

    def _nearest_leds(self, layout, groups):
        """(position, share, cell position): for every sample of every group (p', samples,
        shares), each existing LED nearest to it; a sample as near to several splits its share
        between them."""
        lat = layout.lattice
        aspect, (b1, b2), r2 = lat.aspect, lat.basis, lat.covering_radius2
        den = self.den
        vectors = {}  # bound -> the lattice vectors v with |v|^2 <= bound, times den

        def within(bound):
            if bound not in vectors:
                m1 = isqrt(2 * bound // aspect.q(b1)) + 1
                m2 = isqrt(2 * bound // aspect.q(b2)) + 1
                vs = [(i * b1[0] + j * b2[0], i * b1[1] + j * b2[1])
                      for i in range(-m1, m1 + 1) for j in range(-m2, m2 + 1)]
                # the distances compared are within (sqrt(bound) + r)^2 <= 2 (bound + r^2)
                if 2 * (bound + r2) * den * den >= _INT64_SAFE:
                    raise ValueError(f"the cells of {layout.name} reach too far for exact int64 geometry")
                vectors[bound] = np.array([v for v in vs if aspect.q(v) <= bound], np.int64).reshape(-1, 2) * den
            return vectors[bound]

        out_pos, out_share, out_led = [np.empty((0, 2), np.int64)], [np.empty(0)], [np.empty((0, 2), np.int64)]
        for home, pts, shares in groups:
            bound = 8 * math.ceil(r2)
            while True:
                # the LEDs p' + v there are, for every lattice vector v with |v|^2 <= bound
                cand = np.array(home, np.int64) + within(bound)
                cand = cand[self._inside(cand)]
                if len(cand):
                    dist = _weighted(aspect, pts[:, None, 0] - cand[None, :, 0], pts[:, None, 1] - cand[None, :, 1])
                    best = dist.min(axis=1)
                    # an LED nearer than the one found (distance e) would be within e + r of p',
                    # and (e + r)^2 <= 2 (e^2 + r^2): when that is within the bound, every such
                    # LED was tried
                    if 2 * (Fraction(int(best.max()), den * den) + r2) <= bound:
                        break
                bound *= 4
            hit = dist == best[:, None]
            row, col = np.nonzero(hit)
            out_pos.append(pts[row])
            out_share.append(shares[row] / hit.sum(axis=1)[row])
            out_led.append(cand[col])
        return tuple(np.concatenate(v) for v in (out_pos, out_share, out_led))

    # --- read-outs

    @property
    def totals(self) -> np.ndarray:
        """(cells,) each cell's total share: k² for a regular cell, about k² times its area over
        a regular cell's for the others."""
        out = np.full(len(self.centres), self.shares.sum())
        out[self.edge_cells] = self.edge_mask.astype(np.float64) @ self.shares
        np.add.at(out, self.foreign_cells, self.foreign_shares)
        return out

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cell, numerators, share): every sample of every cell, exact positions (for checking);
        a sample on the boundary of several cells is listed for each, with its share there."""
        reg = np.flatnonzero(self.regular)
        pts = (self.centres[reg, None, :] + self.offsets[None]).reshape(-1, 2)
        cell = np.repeat(reg, len(self.offsets))
        own = self.centres[self.edge_cells, None, :] + self.offsets[None]
        own_cell = np.broadcast_to(self.edge_cells[:, None], self.edge_mask.shape)[self.edge_mask]
        own_share = np.broadcast_to(self.shares, self.edge_mask.shape)[self.edge_mask]
        return (np.concatenate([cell, own_cell, self.foreign_cells]),
                np.concatenate([pts, own[self.edge_mask], self.foreign]),
                np.concatenate([np.tile(self.shares, len(reg)), own_share, self.foreign_shares]))

    def means(self, f) -> np.ndarray:
        """(cells,) float64: the share-weighted mean of f(x_mm, y_mm) over each cell's samples,
        panel mm (origin bottom-left, y up); f is vectorised and called on arrays of at most about
        CHUNK_SAMPLES points. The numpy reference of native_means."""
        cells = len(self.centres)
        total, weight = np.zeros(cells), np.zeros(cells)
        ox, oy = self.offsets_mm[:, 0], self.offsets_mm[:, 1]
        per = max(1, CHUNK_SAMPLES // len(ox))
        # regular cells, then the edge cells' own samples (masked)
        for sel, mask in ((np.flatnonzero(self.regular), None), (self.edge_cells, self.edge_mask)):
            for s in range(0, len(sel), per):
                part = sel[s:s + per]
                x = self.centres_mm[part, 0, None] + ox[None, :]
                y = self.centres_mm[part, 1, None] + oy[None, :]
                w = np.broadcast_to(self.shares, x.shape) if mask is None else mask[s:s + per] * self.shares
                total[part] += (_evaluate(f, x, y) * w).sum(axis=1)
                weight[part] += w.sum(axis=1)
        for s in range(0, len(self.foreign), CHUNK_SAMPLES):
            xy, w = self.foreign_mm[s:s + CHUNK_SAMPLES], self.foreign_shares[s:s + CHUNK_SAMPLES]
            np.add.at(total, self.foreign_cells[s:s + CHUNK_SAMPLES], _evaluate(f, xy[:, 0], xy[:, 1]) * w)
            np.add.at(weight, self.foreign_cells[s:s + CHUNK_SAMPLES], w)
        return total / weight

    def native_means(self, scene: "PanelScene") -> np.ndarray:
        """(cells,) float64: the share-weighted mean of the scene's linear light over each cell's
        samples, computed by the C kernel (resample/scene_means.c) over the same samples as
        means(lambda x, y: srgb.decode(scene(x, y)))."""
        from ..resample import native

        cells = len(self.centres)
        total, weight = np.zeros(cells), np.zeros(cells)
        if self._native is None:
            self._native = (np.ascontiguousarray(self.centres_mm, np.float64),
                            np.ascontiguousarray(np.flatnonzero(self.regular), np.int32),
                            np.ascontiguousarray(self.offsets_mm, np.float64),
                            np.ascontiguousarray(self.shares, np.float64),
                            np.ascontiguousarray(self.edge_cells, np.int32),
                            np.ascontiguousarray(self.edge_mask, np.uint8),
                            np.ascontiguousarray(self.foreign_mm, np.float64),
                            np.ascontiguousarray(self.foreign_shares, np.float64),
                            np.ascontiguousarray(self.foreign_cells, np.int32))
        native.scene_means(scene.kind, scene.param, scene.lut, *self._native, total, weight)
        return total / weight


def _evaluate(f, x, y) -> np.ndarray:
    # a constant f may return a scalar; every sample still needs its own value
    return np.broadcast_to(np.asarray(f(x, y), dtype=np.float64), np.shape(x))


# --- the scenes on a panel: functions of panel mm (origin bottom-left, y up) -> scene value

class PanelScene:
    """A scene on a panel: called as f(x_mm, y_mm) -> sRGB-coded grey in [0, 1] (numpy, the
    reference), and described to the C kernel by (kind, param, lut), which gives its linear light."""

    def __init__(self, f, kind: int, param, lut=None) -> None:
        self._f = f
        self.kind = kind
        self.param = np.ascontiguousarray(param, np.float64)
        self.lut = None if lut is None else np.ascontiguousarray(lut, np.float64)

    def __call__(self, x, y):
        return self._f(x, y)


ZONE_PLATE, CHECKERBOARD = 0, 1  # scene_means.c: LR_ZONE_PLATE, LR_CHECKERBOARD
LUT_N = 4096  # scene_means.c: LR_LUT_N


def _zone_plate_lut() -> np.ndarray:
    """decode(Z2) against the phase 1600 (u^2 + v^2) over one period, LUT_N + 1 points: read with
    linear interpolation its error is below max|g''| (2 pi / LUT_N)^2 / 8, about 1e-6."""
    phase = np.arange(LUT_N + 1) * (2.0 * math.pi / LUT_N)
    return srgb.decode(0.5 * (1.0 + np.sin(phase)))


def zone_plate_on_panel(layout) -> PanelScene:
    """The paper's Z2 where `latpanel stream pattern:zoneplate` always showed it: its unit square is
    the square picture the resampler fitted into the panel (fit contain: the centred square of the
    shorter side, the panel itself when square), the centre of the rings at its bottom-left corner,
    and black (0) beside it on a panel that is not square.

    The old picture's row 0 was Z2's v = 1 (its rows ran y up, v = 1 - row / size), while
    scenes.zone_plate puts v = 0 at the top of its screen (y down): so the scene's y is 1 minus
    the picture's v, which turns the rings' centre back to the bottom-left as before."""
    m = panel_to_source(layout.panel_mm, 1, 1, "contain")  # panel mm -> the unit picture (v down)
    z2 = scenes.zone_plate(1, 1)  # screen coordinates = (u, v) of the unit square

    def f(x, y):
        u = m[0, 0] * x + m[0, 1] * y + m[0, 2]
        w = 1.0 - (m[1, 0] * x + m[1, 1] * y + m[1, 2])  # y up, as the panel's: [0, 1) is half-open alike
        inside = (u >= 0) & (u < 1) & (w >= 0) & (w < 1)
        return np.where(inside, z2(u, w), 0.0)

    param = [m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], LUT_N / (2.0 * math.pi)]
    return PanelScene(f, ZONE_PLATE, param, _zone_plate_lut())


def checkerboard_on_panel(layout, camera: scenes.Camera = scenes.Camera()) -> PanelScene:
    """The paper's checkerboard in perspective (Fig. 8) with the panel as the screen: 1 mm = 1
    screen pixel, the screen's top-left at the panel's top-left (screen y = panel height - y), so
    the sky is at the top. The camera model is invariant under scaling the screen and its
    coordinates together (focal length and principal point scale with the size), so the unit does
    not change the picture; scenes.checkerboard takes the float sizes as it does integers."""
    pw, ph = layout.panel_mm
    g = scenes.checkerboard(pw, ph, camera)

    def f(x, y):
        return g(x, ph - np.asarray(y, dtype=np.float64))

    gx, gy, g0 = camera._ray_affine(pw, ph)
    light, dark, sky = srgb.decode(np.array([scenes.LIGHT, scenes.DARK, scenes.SKY]))
    param = [*gx, *gy, *g0, camera.height, camera.x, camera.z, ph, light, dark, sky]
    return PanelScene(f, CHECKERBOARD, param)


def box_filtered(samples: CellSamples, scene, native: bool = True) -> np.ndarray:
    """(cells,) uint8: each cell's sRGB code of the linear-light mean of scene (panel mm -> [0, 1])
    over its samples. The scene's values are read as sRGB-encoded grey, as the 8-bit codes of a
    pattern picture are, and averaged in linear light like the resampler's area average. A
    PanelScene goes through the C kernel unless native is False (then numpy, the reference)."""
    if native and isinstance(scene, PanelScene):
        return srgb.encode8(samples.native_means(scene))
    return srgb.encode8(samples.means(lambda x, y: srgb.decode(scene(x, y))))


def scene_cells(place, layout, k: int | None = None, cache=True) -> np.ndarray:
    """(cells, 3) uint8 grey in logical order: the scene place(layout) (zone_plate_on_panel,
    checkerboard_on_panel) box-filtered over every cell of layout with the refinement k
    (default_k(layout) when None); the sample points come from `cache` (samples_cache.cell_samples:
    True for the user's cache) when it has them."""
    from .samples_cache import cell_samples

    samples = cell_samples(layout, default_k(layout) if k is None else k, cache)
    grey = box_filtered(samples, place(layout))
    return np.repeat(grey[:, None], 3, axis=1)
