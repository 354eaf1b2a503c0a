"""The integer-arithmetic cells equal, polygon for polygon and vertex for vertex, the cells of the
Fraction algorithm they replaced (tests/geometry_reference.py); their floats are the correctly
rounded exact values."""
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from geometry_reference import cells as reference_cells
from geometry_reference import centres as reference_centres

from latpanel.layout import geometry, load_layout, validate
from latpanel.layout.new import new_document

ROOT = Path(__file__).resolve().parents[1]


def generated():
    # (cells, modules, module mm, family): odd aspects, rows and columns of modules, a general generator
    for name, cells, grid, size, family in [
        ("g64x3", 64, (3, 1), (100, 37.5), "general"),
        ("g16", 16, (1, 1), (10, 10), "korobov"),
        ("g128x6", 128, (2, 3), (80, 45), "korobov"),
        ("g32tall", 32, (1, 4), (12.5, 60), "coprime"),
        ("g256wide", 256, (4, 1), (300, 20), "korobov"),
    ]:
        yield validate(new_document(name, cells, grid, size, family=family), f"{name}.json")


LAYOUTS = [load_layout(str(p)) for p in sorted((ROOT / "hw_layouts").glob("*.json"))] + list(generated())


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.name)
def test_cells_equal_the_fraction_algorithm(layout):
    new, old = geometry.cells(layout), reference_cells(layout)
    assert len(new) == len(old) == layout.cells_total
    for k, (p, q) in enumerate(zip(new, old)):
        assert p == q, k
        assert all(isinstance(c, Fraction) for v in p for c in v)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.name)
def test_cell_vertices_are_the_exact_vertices_rounded(layout):
    xy, start = geometry.cell_vertices(layout)
    old = reference_cells(layout)
    assert list(np.diff(start)) == [len(p) for p in old]
    exact = np.array([[float(x), float(y)] for p in old for x, y in p])  # Fraction -> float rounds once
    assert xy.dtype == np.float64 and np.array_equal(xy, exact)


@pytest.mark.parametrize("layout", LAYOUTS[:3], ids=lambda lay: lay.name)
def test_centres_unchanged(layout):
    assert geometry.centres(layout) == reference_centres(layout)
    d, nums = geometry.centre_numerators(layout)
    assert [(Fraction(x, d), Fraction(y, d)) for x, y in nums] == reference_centres(layout)


def test_large_coordinates_take_the_exact_python_path():
    # a shift with a large denominator makes numerators beyond 2^53: floats still round once
    lay = LAYOUTS[0]
    doc = dict(lay.document)
    module = dict(doc["module"])
    lattice = dict(module["lattice"])
    lattice["shift"] = [float(Fraction(1, 2 ** 40) + Fraction(1, 3 * 2 ** 3)), 2.0 ** -45 + 0.25]
    module["lattice"] = lattice
    doc["module"] = module
    odd = validate(doc, "odd-shift.json")
    d = max(Fraction(s).denominator for s in lattice["shift"])
    assert d * odd.cells * max(odd.grid) >= 2 ** 53  # centre numerators are no exact doubles
    xy, start = geometry.cell_vertices(odd)
    old = reference_cells(odd)
    assert np.array_equal(xy, np.array([[float(x), float(y)] for p in old for x, y in p]))
    assert geometry.cells(odd) == old
