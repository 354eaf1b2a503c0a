"""A picture of the panel at physical scale: cells coloured by scan line, LEDs, indices, modules.

Drawn on the shared Canvas in panel mm (y up; the canvas flips it), so the image is exactly
round(scale * panel mm) pixels.
"""
from __future__ import annotations

import colorsys

from ..canvas import Canvas
from .geometry import cells, centres, to_mm
from .model import Layout

OUTLINE, LED, INK, BORDER = (95, 95, 95), (25, 25, 25), (40, 40, 40), (0, 0, 0)


def line_colours(lines: int) -> list[tuple[int, int, int]]:
    """A pale RGB colour per scan line, hues around the circle from top to bottom."""
    return [tuple(int(255 * c) for c in colorsys.hsv_to_rgb(0.85 * k / lines, 0.35, 0.97)) for k in range(lines)]


def render(layout: Layout, scale: float, indices: bool = True) -> Canvas:
    panel_w, panel_h = layout.panel_mm
    canvas = Canvas(0.0, 0.0, panel_w, panel_h, scale)
    colours = line_colours(layout.scan_lines)
    for cell, poly in enumerate(cells(layout)):
        line = layout.demux[cell % layout.cells][0]
        canvas.polygon([to_mm(layout, p) for p in poly], fill=colours[line], outline=OUTLINE)
    spacing_px = layout.min_dist_mm * scale
    leds = [to_mm(layout, p) for p in centres(layout)]
    canvas.dots(leds, max(1.5, 0.07 * spacing_px), LED)
    if indices:
        _indices(canvas, leds, min(0.5, max(0.22, 0.011 * spacing_px)), 0.22 * layout.min_dist_mm)
    w, h = layout.size_mm
    thick = max(3, round(0.8 * scale))  # half of it falls outside the image at the panel's edge
    for c, r in layout.order:
        canvas.polygon([(c * w, r * h), ((c + 1) * w, r * h), ((c + 1) * w, (r + 1) * h), (c * w, (r + 1) * h)],
                       outline=BORDER, width=thick)
    _legend(canvas, layout)
    return canvas


def _indices(canvas: Canvas, leds, size: float, below_mm: float) -> None:
    """Each LED's global index under it, kept inside the image at the panel's edge."""
    import cv2

    for cell, (x, y) in enumerate(leds):
        text = str(cell)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, size, 1)
        u, v = canvas.px([(x, y - below_mm)])[0] >> Canvas.SUB
        u = min(max(u - tw // 2, 1), canvas.width - tw - 1)
        v = min(max(v + th // 2, th + 1), canvas.height - 2)
        canvas.text_px(text, u, v, size, INK)


def _legend(canvas: Canvas, layout: Layout) -> None:
    """Title box in the top-left corner, translucent so the cells under it stay visible."""
    import cv2

    lat = layout.lattice
    rows = [
        f"{layout.name}  id {layout.layout_id}",
        f"n = {lat.n}, g = ({lat.g[0]}, {lat.g[1]}), {layout.module_count} x {lat.n} cells",
        f"{layout.scan_lines} scan lines (colour), map {layout.demux_rule or 'table'}",
    ]
    size = 0.45
    extents = [cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, size, 1)[0] for t in rows]
    pad, step = 6, max(h for _, h in extents) + 8
    image = canvas.image
    box = image[:min(image.shape[0], step * len(rows) + pad), :min(image.shape[1], max(w for w, _ in extents) + 2 * pad)]
    box[:] = (box * 0.25 + 0.75 * 35).astype(box.dtype)
    for k, text in enumerate(rows):
        canvas.text_px(text, pad, step * (k + 1), size, (255, 255, 255))


def write_png(layout: Layout, path: str, scale: float, indices: bool = True) -> None:
    render(layout, scale, indices).save(path)
