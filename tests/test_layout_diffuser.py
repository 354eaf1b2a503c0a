"""The one-piece diffuser grid (`export --format svg`, style walls), checked from the SVG alone.

The references are computed here from the LED positions (the lattice formula): a point of the panel
belongs to cell i's hole when i is its nearest LED, its distance to the bisector with every other
LED is at least (wall + kerf) / 2 and its distance to the panel's outer edge at least frame + kerf / 2
(cells are Voronoi cells, so the bisectors are their edges). Distances between holes are point to
segment distances. None of it uses the code that writes the SVG.
"""
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from latpanel.cli import main
from layout_reference import document, leds_mm

ROOT = Path(__file__).resolve().parents[1]
NS = "{http://www.w3.org/2000/svg}"
NUMBER = r"-?\d+(?:\.\d+)?"


def export_svg(tmp_path, name, *options):
    out = tmp_path / "grid.svg"
    assert main(["layout", "export", str(ROOT / "hw_layouts" / f"{name}.json"), "--format", "svg", "-o", str(out),
                 *options]) == 0
    return ET.parse(out).getroot()


def closed_path(d):
    """The vertices of a path `M x y L x y ... Z`; fails unless it is one closed polygon."""
    assert re.fullmatch(rf"M {NUMBER} {NUMBER}( L {NUMBER} {NUMBER})+ Z", d), d
    values = [float(v) for v in re.findall(NUMBER, d)]
    return np.array(values).reshape(-1, 2)


def read_grid(root, panel_h):
    """(holes, outline) in panel mm, y up."""
    holes = [closed_path(p.get("d")) for p in root.iter(f"{NS}path") if p.get("id") != "outline"]
    outline = closed_path(next(p for p in root.iter(f"{NS}path") if p.get("id") == "outline").get("d"))
    flip = lambda poly: np.column_stack([poly[:, 0], panel_h - poly[:, 1]])
    return [flip(p) for p in holes], flip(outline)


def area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


def point_segment(p, a, b):
    """Distances from each point p (k, 2) to each segment a -> b (m, 2): (k, m)."""
    ab = b - a
    t = np.clip(np.einsum("kmi,mi->km", p[:, None, :] - a[None], ab) / (ab * ab).sum(axis=1), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(closest - p[:, None, :], axis=2)


def polygon_distance(P, Q):
    """Distance between two disjoint convex polygons: the least vertex-to-edge distance either way."""
    def one_way(A, B):
        return float(point_segment(A, B, np.roll(B, -1, axis=0)).min())
    return min(one_way(P, Q), one_way(Q, P))


def inside_convex(poly, p):
    """Strictly inside a convex polygon of either orientation."""
    cross = [(b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
             for a, b in zip(poly, np.roll(poly, -1, axis=0))]
    return all(c > 0 for c in cross) or all(c < 0 for c in cross)


@pytest.mark.parametrize("name,wall,kerf,frame", [
    ("hex256", 1.0, 0.0, None),
    ("hex256", 1.5, 0.2, 3.0),
    ("rect512", 0.8, 0.15, None),
])
def test_walls_grid_is_one_piece_with_the_asked_walls(name, wall, kerf, frame, tmp_path):
    doc = document(name)
    options = ["--wall", str(wall), "--kerf", str(kerf)] + (["--frame", str(frame)] if frame else [])
    root = export_svg(tmp_path, name, *options)
    frame = wall if frame is None else frame
    cols, rows = doc["modules"]["grid"]
    pw, ph = cols * doc["module"]["size_mm"][0], rows * doc["module"]["size_mm"][1]
    # units are mm, and the outline, offset kerf/2 outwards, is inside the view box
    assert root.get("width") == f"{pw + kerf:g}mm" and root.get("height") == f"{ph + kerf:g}mm"
    vx, vy, vw, vh = (float(v) for v in root.get("viewBox").split())
    assert (vw, vh) == pytest.approx((pw + kerf, ph + kerf)) and (vx, vy) == pytest.approx((-kerf / 2, -kerf / 2))
    holes, outline = read_grid(root, ph)
    leds = leds_mm(doc)
    assert len(holes) == len(leds)  # one closed hole per cell
    k = kerf / 2
    assert sorted(map(tuple, outline.round(9))) == sorted([(-k, -k), (pw + k, -k), (pw + k, ph + k), (-k, ph + k)])

    # holes keep the wall between them (cut paths: wall + kerf) and the frame at the outer edge
    apart = np.linalg.norm(leds[:, None, :] - leds[None, :, :], axis=2)
    spacing = apart[apart > 0].min()
    gaps = []
    for i, j in zip(*np.nonzero(np.tril(apart < 2.2 * spacing, k=-1))):
        gaps.append(polygon_distance(holes[i], holes[j]))
        assert not inside_convex(holes[j], holes[i][0]) and not inside_convex(holes[i], holes[j][0])
    assert min(gaps) >= wall + kerf - 1e-3  # paths are given to 0.0001 mm
    assert min(gaps) == pytest.approx(wall + kerf, abs=1e-3)  # and the walls are not thicker either
    edge = min(min(p[0], pw - p[0], p[1], ph - p[1]) for poly in holes for p in poly)
    assert edge == pytest.approx(frame + k, abs=1e-4)


@pytest.mark.parametrize("name,wall,kerf,frame", [("hex256", 1.2, 0.2, 2.5), ("rect512", 0.8, 0.0, 1.0)])
def test_holes_are_the_cells_less_the_walls(name, wall, kerf, frame, tmp_path):
    """Sample points: inside a hole exactly where the bisector criterion says; areas agree."""
    doc = document(name)
    root = export_svg(tmp_path, name, "--wall", str(wall), "--kerf", str(kerf), "--frame", str(frame))
    cols, rows = doc["modules"]["grid"]
    pw, ph = cols * doc["module"]["size_mm"][0], rows * doc["module"]["size_mm"][1]
    holes, _ = read_grid(root, ph)
    leds = leds_mm(doc)
    rng = np.random.default_rng(11)
    pts = rng.random((20000, 2)) * (pw, ph)
    nearest, clearance = np.empty(len(pts), int), np.empty(len(pts))
    for chunk in range(0, len(pts), 2000):
        p = pts[chunk:chunk + 2000]
        # nearest LED, and the distance to the nearest bisector with any other LED
        d2 = ((p[:, None, :] - leds[None, :, :]) ** 2).sum(axis=2)
        near = d2.argmin(axis=1)
        rows = np.arange(len(p))
        sep = np.linalg.norm(leds[None, :, :] - leds[near][:, None, :], axis=2)
        sep[rows, near] = 1.0
        to_bisector = (d2 - d2[rows, near][:, None]) / (2 * sep)
        to_bisector[rows, near] = np.inf
        nearest[chunk:chunk + 2000] = near
        clearance[chunk:chunk + 2000] = to_bisector.min(axis=1) - (wall + kerf) / 2
    to_edge = np.minimum.reduce([pts[:, 0], pw - pts[:, 0], pts[:, 1], ph - pts[:, 1]]) - (frame + kerf / 2)
    margin = np.minimum(clearance, to_edge)
    expected = margin > 0
    sure = np.abs(margin) > 1e-3  # leave out points within a micrometre of a boundary (paths are rounded)
    found = np.array([inside_convex(holes[c], p) for c, p in zip(nearest, pts)])
    assert (found[sure] == expected[sure]).all()
    # total hole area: the panel less the walls and frame, here estimated from the same criterion
    holes_area = sum(area(h) for h in holes)
    estimate = expected.mean() * pw * ph
    sigma = math.sqrt(expected.mean() * (1 - expected.mean()) / len(pts)) * pw * ph
    assert abs(holes_area - estimate) < 5 * sigma
    assert holes_area < pw * ph - (frame * 2 * (pw + ph) - 4 * frame * frame)  # the frame alone is material


def test_walls_is_the_default_and_outlines_cut_cells_free(tmp_path):
    root = export_svg(tmp_path, "hex256")
    assert root.find(f"{NS}g").get("data-wall-mm") == "1"  # the default: 1 mm walls, frame = wall, kerf 0
    holes = [p for p in root.iter(f"{NS}path") if p.get("id") != "outline"]
    assert len(holes) == 256 and not list(root.iter(f"{NS}line"))
    loose = export_svg(tmp_path, "hex256", "--style", "outlines")
    assert not [p for p in loose.iter(f"{NS}path")] and len(list(loose.iter(f"{NS}line"))) > 256


@pytest.mark.parametrize("argv,message", [
    (["--wall", "8"], "--wall 8: cell "),  # edge cells are narrower than 8 mm walls plus an 8 mm frame
    (["--wall", "1", "--frame", "5"], "too small for 1 mm walls, a 5 mm frame"),
    (["--wall", "0"], "--wall 0: must be more than 0 mm"),
    (["--kerf", "-0.1"], "--kerf -0.1: must be 0 mm or more"),
    (["--style", "outlines", "--wall", "1"], "--wall: only for --style walls"),
])
def test_bad_walls_are_one_line_errors(argv, message, tmp_path, capsys):
    out = tmp_path / "x.svg"
    status = main(["layout", "export", str(ROOT / "hw_layouts" / "hex256.json"), "--format", "svg", "-o", str(out),
                   *argv])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and err.startswith("latpanel: error: ") and message in err, err
    assert not out.exists()


def test_wall_options_need_the_svg_format(tmp_path, capsys):
    status = main(["layout", "export", str(ROOT / "hw_layouts" / "hex256.json"), "--format", "c", "-o",
                   str(tmp_path / "x.h"), "--kerf", "0.1"])
    assert status == 2 and "--kerf: only for --format svg" in capsys.readouterr().err
