"""Rasterization in the lattice basis equals the point-in-primitive test on the cell centres."""
from pathlib import Path

import numpy as np
import pytest

from latpanel.layout import geometry, load_layout
from latpanel.resample import draw_fig15, rasterize
from latpanel.resample.raster import FIG15_SHAPES, _inside, fig15_layout, primitive_mm

ROOT = Path(__file__).resolve().parents[1]


def direct(layout, shapes):
    mm = np.array(layout.size_mm) / layout.cells
    c = np.array([[float(x), float(y)] for x, y in geometry.centres(layout)]) * mm
    out = np.zeros((len(c), 3), np.uint8)
    for s in shapes:
        kind, params = primitive_mm(s)
        out[_inside(kind, params, c)] = s[-1]
    return out


@pytest.mark.parametrize("name", ["hex256", "quad1024", "rect512"])
def test_raster_equals_point_test(name):
    lay = load_layout(str(ROOT / "hw_layouts" / f"{name}.json"))
    pw, ph = lay.panel_mm
    rng = np.random.default_rng(7)
    for _ in range(20):
        pts = rng.uniform([-20, -20], [pw + 20, ph + 20], (3, 2))
        shapes = [("triangle", *map(tuple, pts), (255, 0, 0)),
                  ("circle", tuple(rng.uniform(0, [pw, ph])), float(rng.uniform(3, 60)), (0, 255, 0)),
                  ("line", tuple(pts[0]), tuple(pts[1]), float(rng.uniform(1, 15)), (0, 0, 255))]
        assert (rasterize(lay, shapes) == direct(lay, shapes)).all()


def test_fig15(tmp_path):
    path = tmp_path / "fig15.png"
    colours = draw_fig15(path)
    assert path.stat().st_size > 0
    assert (colours == direct(fig15_layout(), FIG15_SHAPES)).all()
    assert colours.any(axis=1).sum() > 50
