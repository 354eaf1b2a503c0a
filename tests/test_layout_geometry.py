"""Cells are the Voronoi cells of the panel's LEDs: an exact partition of the panel."""
import random
from fractions import Fraction
from pathlib import Path

import pytest

from latpanel.layout import load_layout, validate
from latpanel.layout import geometry
from latpanel.layout.new import new_document

ROOT = Path(__file__).resolve().parents[1]


def layouts():
    yield from (load_layout(str(ROOT / "hw_layouts" / f"{n}.json")) for n in ("hex256", "quad1024", "rect512"))
    # an odd aspect, three modules in a row, a generator not in Korobov form
    yield validate(new_document("odd", 64, (3, 1), (100, 37.5), family="general"), "odd.json")


LAYOUTS = list(layouts())


def inside(poly, p) -> bool:
    """p in the closed convex counter-clockwise polygon, exactly."""
    return all((q[0] - a[0]) * (p[1] - a[1]) - (q[1] - a[1]) * (p[0] - a[0]) >= 0
               for a, q in zip(poly, poly[1:] + poly[:1]))


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda l: l.name)
def test_cells_tile_the_panel_exactly(layout):
    polys = geometry.cells(layout)
    assert len(polys) == layout.cells_total
    w, h = layout.grid[0] * layout.cells, layout.grid[1] * layout.cells
    areas = [geometry.polygon_area(p) for p in polys]
    assert all(a > 0 for a in areas)  # counter-clockwise, not degenerate
    assert sum(areas) == w * h
    assert all(0 <= x <= w and 0 <= y <= h for poly in polys for x, y in poly)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda l: l.name)
def test_every_point_belongs_to_its_nearest_led(layout):
    polys, leds = geometry.cells(layout), geometry.centres(layout)
    aspect = layout.lattice.aspect
    w, h = layout.grid[0] * layout.cells, layout.grid[1] * layout.cells
    rng = random.Random(7)
    for _ in range(200):
        p = (Fraction(rng.randrange(w * 1000), 1000), Fraction(rng.randrange(h * 1000), 1000))
        d = [aspect.q((p[0] - c[0], p[1] - c[1])) for c in leds]
        near = sorted(range(len(leds)), key=d.__getitem__)[:24]  # every cell that can reach p
        assert inside(polys[near[0]], p)
        # no other cell holds it, except on a shared border (equidistant LEDs)
        assert all(d[k] == d[near[0]] for k in near[1:] if inside(polys[k], p))


def test_interior_cells_are_the_fundamental_cell_and_edge_cells_grow():
    layout = LAYOUTS[1]  # quad1024: interior cells straddle module borders
    fundamental = layout.lattice.voronoi_cell
    polys, leds = geometry.cells(layout), geometry.centres(layout)
    translated = [[(c[0] + x, c[1] + y) for x, y in fundamental] for c in leds]
    same = [poly == t for poly, t in zip(polys, translated)]
    assert sum(same) > 0.8 * len(polys)
    n = layout.cells
    straddling = [k for k, poly in enumerate(polys) if same[k] and {x // n for x, _ in poly} == {0, 1}]
    assert straddling  # cells across the vertical module border are plain lattice cells
    # an edge cell holds the part of its lattice cell that is on the panel, and more
    for poly, t, s in zip(polys, translated, same):
        if not s:
            on_panel = [v for v in t if 0 <= v[0] <= 2 * n and 0 <= v[1] <= 2 * n]
            assert all(inside(poly, v) for v in on_panel)


def test_centres_in_mm_lie_in_their_module():
    layout = LAYOUTS[1]
    w, h = layout.size_mm
    for cell, p in enumerate(geometry.centres(layout)):
        c, r = layout.order[cell // layout.cells]
        x, y = geometry.to_mm(layout, p)
        assert c * w <= x < (c + 1) * w and r * h <= y < (r + 1) * h
