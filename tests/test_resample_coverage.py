"""The operator built in C (resample/coverage.c via operator.build) against the numpy closed-form
coverage it replaced, a supersampled point-in-polygon count, and areas worked out by hand."""
from pathlib import Path

import numpy as np
import pytest

from latpanel.layout import geometry, load_layout
from latpanel.resample import operator as area_operator
from latpanel.resample.coverage import coverage as numpy_coverage
from latpanel.resample.fit import apply, panel_to_source

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {n: load_layout(str(ROOT / "hw_layouts" / f"{n}.json")) for n in ("hex256", "quad1024", "rect512")}


def as_dict(cell, pix, area, drop=0.0):
    return {(int(c), int(p)): float(a) for c, p, a in zip(cell, pix, area) if a > drop}


def packed(polys):
    start = np.concatenate([[0], np.cumsum([len(p) for p in polys])])
    return np.concatenate(polys).astype(float), start


def cell_polys_px(layout, w, h, fit, rotate=0, mirror=None):
    m = panel_to_source(layout.panel_mm, w, h, fit, rotate, mirror)
    xy, start = geometry.cell_vertices(layout)
    mm = np.array(layout.size_mm) / layout.cells
    return apply(m, xy * mm), start


def assert_same_operator(op, ref_cell, ref_pix, ref_area, tol=1e-9):
    got = as_dict(*op.expanded())
    ref = as_dict(ref_cell, ref_pix, ref_area)
    # shares of a few 1e-12 px may be dropped by one and kept by the other: only those may differ
    for k in set(got) | set(ref):
        assert abs(got.get(k, 0.0) - ref.get(k, 0.0)) <= tol, k


@pytest.mark.parametrize("name,size,fit,rotate,mirror", [
    ("hex256", (97, 61), "contain", 0, None),
    ("hex256", (64, 64), "stretch", 90, "h"),
    ("quad1024", (320, 180), "cover", 0, None),
    ("quad1024", (123, 257), "contain", 270, "v"),
    ("rect512", (50, 70), "stretch", 180, None),
    ("rect512", (7, 5), "contain", 0, None),  # cells smaller than a pixel
])
def test_operator_equals_the_numpy_coverage(name, size, fit, rotate, mirror):
    w, h = size
    xy, start = cell_polys_px(LAYOUTS[name], w, h, fit, rotate, mirror)
    op = area_operator.build(xy, start, w, h)
    polys = [xy[a:b] for a, b in zip(start[:-1], start[1:])]
    assert_same_operator(op, *numpy_coverage(polys, w, h))
    # the order the kernel and the operator's CSR rely on: cell by cell, pixels ascending
    cell, pix, _ = op.expanded()
    assert (np.diff(cell) >= 0).all() and (np.diff(pix)[np.diff(cell) == 0] > 0).all()
    ref_area = [abs(0.5 * (np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(np.roll(p[:, 0], -1), p[:, 1])))
                for p in polys]
    assert np.allclose(op.cell_area_px, ref_area, rtol=1e-12, atol=1e-12)


def cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def supersampled(poly, w, h, sub=32):
    """Per pixel, the share of sub x sub sample points inside the closed convex polygon."""
    s = 1 if cross(poly[1] - poly[0], poly[2] - poly[1]) >= 0 else -1
    us = (np.arange(w * sub) + 0.5) / sub
    vs = (np.arange(h * sub) + 0.5) / sub
    U, V = np.meshgrid(us, vs)
    ins = np.ones(U.shape, bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        ins &= s * ((b[0] - a[0]) * (V - a[1]) - (b[1] - a[1]) * (U - a[0])) >= 0
    return ins.reshape(h, sub, w, sub).mean(axis=(1, 3))


def test_random_convex_polygons_match_point_sampling():
    rng = np.random.default_rng(11)
    w, h = 13, 9
    polys = []
    for _ in range(40):
        pts = rng.uniform([-3, -3], [w + 3, h + 3], (12, 2))
        # convex hull (monotone chain), counter-clockwise or, every other one, clockwise
        pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
        hull = []
        for seq in (pts, pts[::-1]):
            part = []
            for p in seq:
                while len(part) >= 2 and cross(part[-1] - part[-2], p - part[-2]) <= 0:
                    part.pop()
                part.append(p)
            hull += part[:-1]
        hull = np.array(hull)
        polys.append(hull if len(polys) % 2 else hull[::-1])
    op = area_operator.build(*packed(polys), w, h)
    got = as_dict(*op.expanded())
    for c, poly in enumerate(polys):
        grid = supersampled(poly, w, h)
        mine = np.zeros((h, w))
        for (cc, p), a in got.items():
            if cc == c:
                mine[p // w, p % w] = a
        assert np.abs(mine - grid).max() <= 0.07, c  # sampling error: edge length in a pixel / 32


def test_hand_computed_areas():
    # an integer rectangle: full pixels of area exactly 1, nothing partial
    rect = np.array([[1, 1], [4, 1], [4, 3], [1, 3]], float)
    # a diamond through the centres of a 4 x 4 block: 4 full pixels, 8 half pixels
    diamond = np.array([[2, 0], [4, 2], [2, 4], [0, 2]], float) + [5, 0]
    # a triangle inside one pixel, clockwise; a polygon wholly outside the picture
    tiny = np.array([[0.25, 4.25], [0.25, 4.75], [0.75, 4.25]])
    outside = np.array([[-3, -3], [-1, -3], [-1, -1]], float)
    op = area_operator.build(*packed([rect, diamond, tiny, outside]), 10, 6)
    got = as_dict(*op.expanded())
    assert {k: a for k, a in got.items() if k[0] == 0} == {(0, v * 10 + u): 1.0 for v in (1, 2) for u in (1, 2, 3)}
    d = {(u, v): a for (c, p), a in got.items() if c == 1 for u, v in [(p % 10 - 5, p // 10)]}
    assert {k for k, a in d.items() if a == 1.0} == {(1, 1), (2, 1), (1, 2), (2, 2)}
    halves = {(0, 1), (0, 2), (1, 0), (2, 0), (3, 1), (3, 2), (1, 3), (2, 3)}
    assert set(d) == halves | {(1, 1), (2, 1), (1, 2), (2, 2)}
    assert all(abs(d[k] - 0.5) < 1e-12 for k in halves)
    assert [(p, a) for (c, p), a in got.items() if c == 2] == [(40, pytest.approx(0.125, abs=1e-14))]
    assert not [k for k in got if k[0] == 3]
    assert np.allclose(op.cell_area_px, [6, 8, 0.125, 2])


def test_growing_the_output_gives_the_same_operator():
    w, h = 120, 90
    xy, start = cell_polys_px(LAYOUTS["hex256"], w, h, "contain")
    a = area_operator.build(xy, start, w, h)
    b = area_operator.build(xy, start, w, h, room=(1, 1))
    for k, v in a.arrays().items():
        assert np.array_equal(v, b.arrays()[k]), k


def test_sources_too_large_for_32_bit_indexes_are_refused():
    with pytest.raises(ValueError, match="too large"):
        area_operator.build(np.zeros((3, 2)), np.array([0, 3]), 40000, 20000)


def test_problem_finds_out_of_range_indexes():
    w, h = 64, 48
    xy, start = cell_polys_px(LAYOUTS["hex256"], w, h, "contain")
    op = area_operator.build(xy, start, w, h)
    assert op.problem(256) is None
    assert op.problem(255) is not None
    arrays = op.arrays()
    for name, value in [("run_len", w + 1), ("part_pix", w * h), ("run_cell", 256), ("part_cell", -1),
                        ("part_area", np.nan)]:
        bad = dict(arrays)
        bad[name] = arrays[name].copy()
        bad[name][0] = value
        assert area_operator.AreaOperator(w, h, **bad).problem(256) is not None, name
    bad = dict(arrays, run_pix=arrays["run_pix"].astype(np.int64))
    assert area_operator.AreaOperator(w, h, **bad).problem(256) is not None
