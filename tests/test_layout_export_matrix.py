"""`latpanel layout export --format xlights | ledmap`: the cells on a rectangular grid for lighting
software, read back with parsers this project did not write (xml.etree, json) and checked against
the cells' positions from the pick-and-place CSV: every cell at exactly one position, and the
grid's columns and rows in the order of the cells' x and (falling) y."""
from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from latpanel.cli import main
from latpanel.layout.load import load_layout

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ["hex256", "quad1024", "rect512"]


def export(tmp_path, capsys, name, fmt, ext):
    out = tmp_path / f"{name}{ext}"
    assert main(["layout", "export", name, "--format", fmt, "-o", str(out)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    return out


def positions(tmp_path, capsys, name):
    """cell -> (x, y) in panel mm, from the csv export."""
    out = export(tmp_path, capsys, name, "csv", ".csv")
    return {int(r["cell"]): (float(r["x_mm"]), float(r["y_mm"])) for r in csv.DictReader(out.open())}


def check_grid(w, h, grid, where, layout):
    cells = layout.cells_total
    placed = {}
    for row in range(h):
        for col in range(w):
            c = grid[row][col]
            if c >= 0:
                assert c not in placed, f"cell {c} at two positions"
                placed[c] = (col, row)
    assert sorted(placed) == list(range(cells))
    # no finer than the pitch d / sqrt(2) that always separates the cells needs
    d = layout.min_dist_mm
    pw, ph = layout.panel_mm
    assert w <= math.ceil(pw / (d / math.sqrt(2))) + 1 and h <= math.ceil(ph / (d / math.sqrt(2))) + 1
    for a in range(cells):
        for b in range(a + 1, cells):
            (xa, ya), (xb, yb) = where[a], where[b]
            (ca, ra), (cb, rb) = placed[a], placed[b]
            if xa + 1e-3 < xb:
                assert ca <= cb
            if ya + 1e-3 < yb:
                assert ra >= rb  # row 0 at the top


@pytest.mark.parametrize("name", LAYOUTS)
def test_wled_ledmap(tmp_path, capsys, name):
    got = json.loads(export(tmp_path, capsys, name, "ledmap", ".json").read_text())
    w, h, flat = got["width"], got["height"], got["map"]
    assert len(flat) == w * h and all(isinstance(v, int) for v in flat)
    grid = [flat[r * w:(r + 1) * w] for r in range(h)]
    check_grid(w, h, grid, positions(tmp_path, capsys, name), load_layout(str(ROOT / "hw_layouts" / f"{name}.json")))


@pytest.mark.parametrize("name", ["hex256", "rect512"])
def test_xlights_custom_model(tmp_path, capsys, name):
    root = ET.parse(export(tmp_path, capsys, name, "xlights", ".xmodel")).getroot()
    assert root.tag == "custommodel" and root.get("StringType") == "RGB Nodes"
    w, h = int(root.get("parm1")), int(root.get("parm2"))
    rows = root.get("CustomModel").split(";")
    assert len(rows) == h and all(len(r.split(",")) == w for r in rows)
    grid = [[int(v) - 1 if v else -1 for v in r.split(",")] for r in rows]
    check_grid(w, h, grid, positions(tmp_path, capsys, name), load_layout(str(ROOT / "hw_layouts" / f"{name}.json")))
