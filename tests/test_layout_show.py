"""`layout show`'s picture: legend off the panel, a colour key, readable labels, modules and chain.

Pixel tests on the rendered image. Where things should be is computed here from the layout's
numbers (LED and module-centre positions from the lattice formula at `scale` px/mm inside the
panel's box); colours are compared exactly where the drawing is flat (no anti-aliasing).
"""
from pathlib import Path

import numpy as np
import pytest

from latpanel.cli import main
from latpanel.layout import load_layout
from latpanel.layout.draw import ARROW, line_colours, picture_size, render

ROOT = Path(__file__).resolve().parents[1]
CASES = [("hex256", 4.0), ("rect512", 2.5), ("quad1024", 4.0), ("quad1024", 1.0)]


def layout_of(name):
    return load_layout(str(ROOT / "hw_layouts" / f"{name}.json"))


def led_pixels(layout, panel, scale):
    """(u, v) pixel of every LED by global index: the lattice formula, y flipped, at the panel's box."""
    doc = layout.document
    n = doc["module"]["cells"]
    g1, g2 = doc["module"]["lattice"]["g"]
    s1, s2 = doc["module"]["lattice"]["shift"]
    w, h = doc["module"]["size_mm"]
    ph = doc["modules"]["grid"][1] * h
    cols = doc["modules"]["grid"][0]
    out = []
    for m in range(layout.module_count):
        c, r = m % cols, m // cols  # the shipped layouts are in "rows" order
        for i in range(n):
            x, y = c * w + (i * g1 / n + s1) % 1.0 * w, r * h + (i * g2 / n + s2) % 1.0 * h
            out.append((panel.x + x * scale, panel.y + (ph - y) * scale))
    return np.array(out)


def bgr(rgb):
    return np.array(rgb[::-1], np.uint8)


@pytest.mark.parametrize("name,scale", CASES)
def test_the_legend_is_off_the_panel(name, scale):
    layout = layout_of(name)
    with_legend, without = render(layout, scale), render(layout, scale, legend=False)
    p = with_legend.plan.panel
    assert (p.w, p.h) == (round(layout.panel_mm[0] * scale), round(layout.panel_mm[1] * scale))
    # the panel's box is where the cells are: LED pixels are dark (the LED dot), all but those under a
    # module's box or an arrow
    leds = led_pixels(layout, p, scale).round().astype(int)
    boxed = lambda u, v: any(b.x <= u < b.x + b.w and b.y <= v < b.y + b.h for b in with_legend.module_boxes)
    arrow = lambda px: abs(int(px[2]) - ARROW[0]) < 60 and px[1] < 120 and px[0] < 120
    for u, v in leds:
        px = with_legend.image[v, u]
        assert px.max() < 120 or boxed(u, v) or arrow(px), (u, v, px)
    differs = (with_legend.image != without.image).any(axis=2)
    assert differs.any()  # a legend was drawn ...
    rows, cols = np.nonzero(differs)
    on_panel = (cols >= p.x) & (cols < p.x + p.w) & (rows >= p.y) & (rows < p.y + p.h)
    assert not on_panel.any()  # ... and not one of its pixels is on the panel
    assert rows.min() >= p.y + p.h  # it is below it
    assert not with_legend.plan.legend.overlaps(p)


@pytest.mark.parametrize("name,scale", CASES)
def test_key_colours_are_the_scan_line_colours_and_the_cells_use_them(name, scale):
    layout = layout_of(name)
    picture = render(layout, scale, indices=False)
    colours = line_colours(layout.scan_lines)
    assert picture.plan.key_lines == list(range(layout.scan_lines))  # every line has its swatch
    for line, box in enumerate(picture.plan.swatches):
        patch = picture.image[box.y + 2:box.y + box.h - 2, box.x + 2:box.x + box.w - 2].reshape(-1, 3)
        share = (patch == bgr(colours[line])).all(axis=1).mean()
        assert share > 0.5, (line, share)  # the swatch's fill, around the line's number
    # cells: a point a third of the spacing above each LED is inside its cell, in its scan line's colour
    above = layout.min_dist_mm * scale / 3
    if above < 5:
        return  # cells only a few pixels across: their interiors are all outline and dot
    p = picture.plan.panel
    border = max(3, round(0.8 * scale))  # module borders are drawn this thick
    hits = total = 0
    for cell, (u, v) in enumerate(led_pixels(layout, p, scale)):
        u, v = int(round(u)), int(round(v - above))
        if not (p.x + border <= u < p.x + p.w - border and p.y + border <= v < p.y + p.h - border):
            continue  # outside the panel, or on its border line
        if any(b.x <= u < b.x + b.w and b.y <= v < b.y + b.h for b in picture.module_boxes):
            continue
        line = layout.demux[cell % layout.cells][0]
        total += 1
        hits += (picture.image[v, u] == bgr(colours[line])).all()
    assert total > 0.8 * layout.cells_total and hits / total > 0.98  # all but those under an arrow


@pytest.mark.parametrize("name,scale", [("hex256", 4.0), ("rect512", 2.5), ("quad1024", 4.0)])
def test_labels_are_inside_the_panel_and_inked(name, scale):
    layout = layout_of(name)
    picture = render(layout, scale)
    assert picture.plan.labels.size is not None
    boxes = picture.label_boxes
    assert len(boxes) == layout.cells_total
    p = picture.plan.panel
    h, w = picture.image.shape[:2]
    for box in boxes:
        assert 0 <= box.x and box.x + box.w <= w and 0 <= box.y and box.y + box.h <= h  # never cut off
        assert p.x <= box.x and box.x + box.w <= p.x + p.w and p.y <= box.y and box.y + box.h <= p.y + p.h
        ink = picture.image[box.y:box.y + box.h, box.x:box.x + box.w]
        assert (ink.max(axis=2) < 110).any()
    # the label of each LED is near it (under it, unless pushed in at the panel's edge)
    leds = led_pixels(layout, p, scale)
    spacing = layout.min_dist_mm * scale
    for box, (u, v) in zip(boxes, leds):
        assert abs(box.x + box.w / 2 - u) < spacing and -spacing < box.y - v < spacing


def test_labels_are_left_out_when_too_small_and_the_legend_says_so():
    layout = layout_of("quad1024")
    picture = render(layout, 1.0)  # cells 10 px apart: 4-digit labels would be 3 px high
    assert picture.plan.labels.size is None and picture.label_boxes == []
    assert "left out" in picture.plan.labels.note and "--scale" in picture.plan.labels.note
    assert picture.plan.labels.note in [text for text, _, _ in picture.plan.rows]
    # a scale the note names is one at which they are drawn
    suggested = float(picture.plan.labels.note.split("--scale ")[1].split()[0])
    assert render(layout, suggested).plan.labels.size is not None


@pytest.mark.parametrize("name,scale", [("quad1024", 4.0), ("quad1024", 1.0), ("hex256", 2.0)])
def test_module_numbers_and_chain_arrows_are_drawn(name, scale):
    layout = layout_of(name)
    picture = render(layout, scale, indices=False)
    image, p = picture.image, picture.plan.panel
    w, h = layout.size_mm
    rows = layout.grid[1]
    centres = [(p.x + (c + 0.5) * w * scale, p.y + (rows - r - 0.5) * h * scale) for c, r in layout.order]
    crops = []
    for m, (u, v) in enumerate(centres):
        u, v = int(round(u)), int(round(v))
        crop = image[v - 6:v + 7, u - 40:u + 41]
        white = (crop == 255).all(axis=2).mean()
        dark = (crop.max(axis=2) < 100).mean()
        assert white > 0.3 and dark > 0.03, (m, white, dark)  # a white box with dark text at the centre
        crops.append(crop)
    for a in range(len(crops)):
        for b in range(a):
            assert (crops[a] != crops[b]).any()  # different numbers
    red = bgr(ARROW)
    for (u0, v0), (u1, v1) in zip(centres, centres[1:]):
        found = 0
        for t in np.linspace(0.3, 0.7, 21):
            u, v = int(round(u0 + t * (u1 - u0))), int(round(v0 + t * (v1 - v0)))
            patch = image[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3).astype(int)
            found += (np.abs(patch - red).max(axis=1) < 40).any()
        assert found >= 15  # the arrow runs from one module to the next


def test_a_key_of_many_scan_lines_shows_every_kth(tmp_path, capsys):
    path = tmp_path / "tall.json"
    assert main(["layout", "new", "tall", "--cells", "1024", "--modules", "1x1", "--module-size", "100x100",
                 "--scan-lines", "256", "-o", str(path)]) == 0
    layout = load_layout(str(path))
    picture = render(layout, 2.0, indices=False)
    lines = picture.plan.key_lines
    assert lines == list(range(0, 256, 4)) and len(picture.plan.swatches) == 64
    assert any("lines 0, 4, 8 ... of 256" in text for text, _, _ in picture.plan.rows)
    colours = line_colours(256)
    for line, box in zip(lines, picture.plan.swatches):
        patch = picture.image[box.y + 2:box.y + box.h - 2, box.x + 2:box.x + box.w - 2].reshape(-1, 3)
        assert (patch == bgr(colours[line])).all(axis=1).mean() > 0.4
    assert picture.image.shape[0] < picture.plan.panel.h + 600  # the legend stays a strip


def test_show_writes_the_picture_it_plans(tmp_path, capsys):
    import cv2

    layout = layout_of("quad1024")
    out = tmp_path / "q.png"
    assert main(["layout", "show", str(ROOT / "hw_layouts" / "quad1024.json"), "-o", str(out), "--scale", "2"]) == 0
    image = cv2.imread(str(out))
    assert image.shape[1::-1] == picture_size(layout, 2.0)
