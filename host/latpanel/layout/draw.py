"""A picture of the panel at physical scale: cells coloured by scan line, LEDs, indices, modules.

The panel is drawn at exactly `scale` pixels per mm (round(scale * panel mm) pixels) inside a margin,
so module borders and the labels of edge cells are whole, and a legend strip below it says what the
picture shows: the layout, a key of the scan-line colours, what the module numbers and arrows are
(each module's place in the chain or select order, arrows from one to the next), and whether cell
labels are drawn. Nothing of the legend lies on the panel.

Speed: every cell of one colour is filled by one fillPoly call and all outlines by one polylines call,
from the float vertices of geometry.cell_vertices; only LEDs and labels are drawn one by one.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass, field

import numpy as np

from .geometry import cell_vertices
from .model import Layout
from .points import exact_points

OUTLINE, LED, INK, BORDER, ARROW = (95, 95, 95), (25, 25, 25), (40, 40, 40), (0, 0, 0), (200, 30, 30)
BACKGROUND, MODULE_BOX = (255, 255, 255), (255, 255, 255)
SUB = 4  # fixed-point bits for sub-pixel anti-aliased drawing
FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX (not importing cv2 at module load)
LEGEND_MIN_SIZE, LEGEND_MAX_SIZE, LEGEND_PX_PER_SIZE, LEGEND_PAD = 0.45, 1.2, 2000, 8  # legend font grows with the picture
LABEL_MAX_SIZE = 0.5  # cell labels never larger than this font scale
LABEL_MIN_PX = 7  # digits shorter than this many pixels are unreadable: labels are left out instead
LABEL_WIDTH, LABEL_HEIGHT = 0.8, 0.3  # a label fits in this fraction of the cell spacing across / up
MAX_KEY = 64  # at most this many swatches in the colour key: with more scan lines, every k-th one


def line_colours(lines: int) -> list[tuple[int, int, int]]:
    """A pale RGB colour per scan line, hues around the circle from top to bottom."""
    return [tuple(int(255 * c) for c in colorsys.hsv_to_rgb(0.85 * k / lines, 0.35, 0.97)) for k in range(lines)]


@dataclass(frozen=True)
class Box:
    """A pixel rectangle: x right, y down, [x, x + w) x [y, y + h)."""

    x: int
    y: int
    w: int
    h: int

    def overlaps(self, other: "Box") -> bool:
        return (self.x < other.x + other.w and other.x < self.x + self.w
                and self.y < other.y + other.h and other.y < self.y + self.h)


def _text_size(text: str, size: float, thickness: int = 1) -> tuple[int, int, int]:
    """(width, height above the baseline, depth below it) in pixels."""
    import cv2

    (w, h), base = cv2.getTextSize(text, FONT, size, thickness)
    return w, h, base


@dataclass(frozen=True)
class LabelSize:
    size: float | None  # font scale of the cell labels, None when they are left out
    note: str  # the legend's line about them


def label_size(layout: Layout, scale: float, indices: bool = True) -> LabelSize:
    """The font scale for cell labels from the cell spacing in pixels, or None when they would not fit."""
    if not indices:
        return LabelSize(None, "cell labels: off (--no-indices)")
    widest = str(layout.cells_total - 1)
    w1, h1, _ = _text_size(widest, 1.0)
    spacing = layout.min_dist_mm * scale
    size = min(LABEL_MAX_SIZE, LABEL_WIDTH * spacing / w1, LABEL_HEIGHT * spacing / h1)
    if size * h1 >= LABEL_MIN_PX:
        return LabelSize(size, "cell labels: global index = place of the module x cells per module + lattice index")
    need = max(LABEL_MIN_PX / h1 * w1 / LABEL_WIDTH, LABEL_MIN_PX / LABEL_HEIGHT)  # spacing in px
    return LabelSize(None, f"cell labels left out: cells are {spacing:.0f} px apart, {len(widest)}-digit labels "
                           f"need {need:.0f} px (--scale {need / layout.min_dist_mm:.2g} or more)")


@dataclass
class Plan:
    """Where everything goes, computed without drawing (so the size is known before any work)."""

    width: int
    height: int
    margin: int
    panel: Box  # the panel at physical scale
    legend: Box  # the strip below it
    rows: list[tuple[str, int, int]]  # legend text, baseline-left pixel position
    swatches: list[Box]  # the key: swatch k has the colour of scan line key_lines[k]
    key_lines: list[int]
    labels: LabelSize
    font: tuple[float, int]  # the legend's font scale and thickness


def plan(layout: Layout, scale: float, indices: bool = True) -> Plan:
    pw, ph = (int(round(s * scale)) for s in layout.panel_mm)
    margin = max(10, 2 * _border_px(layout, scale))
    labels = label_size(layout, scale, indices)
    lat = layout.lattice
    order = "chain" if layout.addressing == "chain" else "select"
    rows = [
        f"{layout.name}  id {layout.layout_id}: {layout.module_count} x {lat.n} cells, g = ({lat.g[0]}, {lat.g[1]}), "
        f"{layout.panel_mm[0]:g} x {layout.panel_mm[1]:g} mm at {scale:g} px/mm",
        f"module k: the module at place k (from 0) of the {order} order; red arrows: from each to the next",
        labels.note,
        f"fill colour = scan line (demux map {layout.demux_rule or 'table'}):",
    ]
    key_step = -(-layout.scan_lines // MAX_KEY)
    key_lines = list(range(0, layout.scan_lines, key_step))
    if key_step > 1:
        rows[-1] = rows[-1][:-1] + f", lines 0, {key_step}, {2 * key_step} ... of {layout.scan_lines}:"
    size = min(LEGEND_MAX_SIZE, max(LEGEND_MIN_SIZE, (pw + 2 * margin) / LEGEND_PX_PER_SIZE))
    font = (size, 1 if size < 0.8 else 2)
    _, th, tb = _text_size("Ag", *font)
    row_step = th + tb + 6
    width = max(pw + 2 * margin, max(_text_size(t, *font)[0] for t in rows) + 2 * LEGEND_PAD)
    sw = max(round(3 * th), _text_size(str(layout.scan_lines - 1), *font)[0] + th)
    sh = th + tb + th
    per_row = max(1, (width - 2 * LEGEND_PAD + 4) // (sw + 4))
    top = ph + 2 * margin
    text_rows = [(t, LEGEND_PAD, top + LEGEND_PAD + th + k * row_step) for k, t in enumerate(rows)]
    key_top = top + LEGEND_PAD + len(rows) * row_step
    swatches = [Box(LEGEND_PAD + (k % per_row) * (sw + 4), key_top + (k // per_row) * (sh + 4), sw, sh)
                for k in range(len(key_lines))]
    height = swatches[-1].y + sh + LEGEND_PAD
    return Plan(width, height, margin, Box(margin, margin, pw, ph), Box(0, top, width, height - top),
                text_rows, swatches, key_lines, labels, font)


def picture_size(layout: Layout, scale: float, indices: bool = True) -> tuple[int, int]:
    """(width, height) in pixels of the picture `layout show` writes: the panel, its margin, the legend."""
    p = plan(layout, scale, indices)
    return p.width, p.height


def _border_px(layout: Layout, scale: float) -> int:
    """Module borders: 0.8 mm (3 px at least), but never more than 5 % of a module's side, so a
    tiny module is not buried under its own border."""
    side_px = min(layout.size_mm) * scale
    return min(max(3, round(0.8 * scale)), max(1, round(0.05 * side_px)))


@dataclass
class Picture:
    image: np.ndarray  # BGR
    plan: Plan
    module_boxes: list[Box] = field(default_factory=list)  # by place in the order
    label_boxes: list[Box] = field(default_factory=list)  # by global cell index, when labels are drawn


class _Frame:
    """Panel mm (y up) to fixed-point pixels (y down) of the panel's place in the picture."""

    def __init__(self, layout: Layout, scale: float, panel: Box):
        self.scale, self.x0, self.top = scale, panel.x, panel.y + layout.panel_mm[1] * scale

    def px(self, mm: np.ndarray) -> np.ndarray:
        u = mm[..., 0] * self.scale + self.x0
        v = self.top - mm[..., 1] * self.scale
        return np.rint(np.stack([u, v], axis=-1) * (1 << SUB)).astype(np.int32)


def _bgr(rgb) -> tuple[int, int, int]:
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


def led_positions_mm(layout: Layout) -> np.ndarray:
    """(cells_total, 2) centre of every LED in panel mm by global index."""
    lat = layout.lattice
    den, pts = exact_points(lat.n, lat.g, layout.document["module"]["lattice"]["shift"])
    w, h = layout.size_mm
    local = np.array(pts, dtype=float) / den * (w, h)
    origins = np.array(layout.order, dtype=float) * (w, h)
    return (origins[:, None, :] + local[None, :, :]).reshape(-1, 2)


def render(layout: Layout, scale: float, indices: bool = True, legend: bool = True) -> Picture:
    import cv2

    p = plan(layout, scale, indices)
    image = np.empty((p.height, p.width, 3), np.uint8)
    image[:] = _bgr(BACKGROUND)
    picture = Picture(image, p)
    frame = _Frame(layout, scale, p.panel)
    _cells(image, layout, frame)
    w, h = layout.size_mm
    thick = _border_px(layout, scale)
    for c, r in layout.order:
        corners = np.array([(c * w, r * h), ((c + 1) * w, r * h), ((c + 1) * w, (r + 1) * h), (c * w, (r + 1) * h)])
        cv2.polylines(image, [frame.px(corners)], True, _bgr(BORDER), thick, cv2.LINE_AA, SUB)
    leds = led_positions_mm(layout)
    spacing_px = layout.min_dist_mm * scale
    dot = max(1.5, 0.07 * spacing_px)
    r = max(1, int(round(dot * (1 << SUB))))
    colour = _bgr(LED)
    for q in frame.px(leds).tolist():
        cv2.circle(image, q, r, colour, -1, cv2.LINE_AA, SUB)
    if p.labels.size is not None:
        inset = thick // 2 + 2  # clear of the panel's border line
        inside = Box(p.panel.x + inset, p.panel.y + inset, p.panel.w - 2 * inset, p.panel.h - 2 * inset)
        picture.label_boxes = _labels(image, leds, frame, inside, p.labels.size, dot)
    picture.module_boxes = _modules(image, layout, frame, scale)
    if legend:
        _legend(image, layout, p)
    return picture


def _cells(image, layout: Layout, frame: _Frame) -> None:
    import cv2

    xy, start = cell_vertices(layout)
    n = layout.cells
    pts = frame.px(xy * (layout.size_mm[0] / n, layout.size_mm[1] / n))
    polys = [pts[a:b] for a, b in zip(start[:-1].tolist(), start[1:].tolist())]  # np.split is 30x slower
    line_of_cell = np.array([line for line, _ in layout.demux])[np.arange(layout.cells_total) % n]
    for line, colour in enumerate(line_colours(layout.scan_lines)):
        members = np.flatnonzero(line_of_cell == line)
        if len(members):
            cv2.fillPoly(image, [polys[k] for k in members], _bgr(colour), cv2.LINE_AA, SUB)
    cv2.polylines(image, polys, True, _bgr(OUTLINE), 1, cv2.LINE_AA, SUB)


def _labels(image, leds, frame: _Frame, panel: Box, size: float, dot_px: float) -> list[Box]:
    """Each LED's global index under it, kept inside `panel` (never cut by the picture's edge)."""
    import cv2

    centre = frame.px(leds) / (1 << SUB)
    extents: dict[int, tuple[int, int, int]] = {}
    boxes = []
    for cell, (u, v) in enumerate(centre.tolist()):
        text = str(cell)
        if len(text) not in extents:
            extents[len(text)] = _text_size(text, size)
        tw, th, tb = extents[len(text)]
        x = min(max(int(round(u - tw / 2)), panel.x), panel.x + panel.w - tw)
        y = int(round(v + dot_px + 1))
        if y + th + tb > panel.y + panel.h:  # no room under an LED at the bottom edge: above it
            y = int(round(v - dot_px - 1)) - th - tb
        y = min(max(y, panel.y), panel.y + panel.h - th - tb)
        cv2.putText(image, text, (x, y + th), FONT, size, _bgr(INK), 1, cv2.LINE_AA)
        boxes.append(Box(x, y, tw, th + tb))
    return boxes


def _modules(image, layout: Layout, frame: _Frame, scale: float) -> list[Box]:
    """Each module's place in the order, boxed at its centre, and arrows from each to the next."""
    import cv2

    w, h = layout.size_mm
    size = min(1.0, max(0.5, min(w, h) * scale / 1000))
    thickness = 1 if size < 0.8 else 2
    centres = frame.px(np.array([((c + 0.5) * w, (r + 0.5) * h) for c, r in layout.order])) / (1 << SUB)
    boxes = []
    for place, (u, v) in enumerate(centres.tolist()):
        tw, th, tb = _text_size(f"module {place}", size, thickness)
        pad = max(3, th // 3)
        boxes.append(Box(int(round(u - tw / 2)) - pad, int(round(v - (th + tb) / 2)) - pad, tw + 2 * pad,
                         th + tb + 2 * pad))
    arrow = max(2, round(min(w, h) * scale / 200))
    for k in range(len(boxes) - 1):
        a, b = np.array(centres[k]), np.array(centres[k + 1])
        d = b - a
        length = float(np.hypot(*d))
        if length == 0:
            continue
        u = d / length
        ta, tb = _exit(boxes[k], u) + 2 * arrow, _exit(boxes[k + 1], u) + 2 * arrow
        if ta + tb >= length:
            continue
        p0, p1 = a + u * ta, b - u * tb
        tip = min(0.5, (6 * arrow + 6) / (length - ta - tb))
        cv2.arrowedLine(image, tuple(int(round(c)) for c in p0), tuple(int(round(c)) for c in p1), _bgr(ARROW),
                        arrow, cv2.LINE_AA, 0, tip)
    for place, box in enumerate(boxes):
        cv2.rectangle(image, (box.x, box.y), (box.x + box.w - 1, box.y + box.h - 1), _bgr(MODULE_BOX), -1)
        cv2.rectangle(image, (box.x, box.y), (box.x + box.w - 1, box.y + box.h - 1), _bgr(BORDER), thickness)
        _, th, tb = _text_size(f"module {place}", size, thickness)
        pad = (box.h - th - tb) // 2
        cv2.putText(image, f"module {place}", (box.x + pad, box.y + pad + th), FONT, size, _bgr(INK), thickness,
                    cv2.LINE_AA)
    return boxes


def _exit(box: Box, u) -> float:
    """Distance from a box's centre to its edge along the unit direction u."""
    hw, hh = box.w / 2, box.h / 2
    return min(hw / abs(u[0]) if u[0] else np.inf, hh / abs(u[1]) if u[1] else np.inf)


def _legend(image, layout: Layout, p: Plan) -> None:
    import cv2

    cv2.line(image, (0, p.legend.y), (p.width - 1, p.legend.y), _bgr(OUTLINE), 1)
    size, thickness = p.font
    for text, u, v in p.rows:
        cv2.putText(image, text, (u, v), FONT, size, _bgr(INK), thickness, cv2.LINE_AA)
    colours = line_colours(layout.scan_lines)
    for box, line in zip(p.swatches, p.key_lines):
        colour = colours[line]
        cv2.rectangle(image, (box.x, box.y), (box.x + box.w - 1, box.y + box.h - 1), _bgr(colour), -1)
        cv2.rectangle(image, (box.x, box.y), (box.x + box.w - 1, box.y + box.h - 1), _bgr(OUTLINE), 1)
        tw, th, _ = _text_size(str(line), size, thickness)
        cv2.putText(image, str(line), (box.x + (box.w - tw) // 2, box.y + (box.h + th) // 2), FONT, size,
                    _bgr(INK), thickness, cv2.LINE_AA)


def write_png(layout: Layout, path: str, scale: float, indices: bool = True) -> tuple[int, int]:
    """Draws and writes the picture (PNG or JPEG by the name); returns its (width, height) in pixels."""
    from ..outputs import write_picture

    picture = render(layout, scale, indices)
    write_picture(path, picture.image)
    return picture.plan.width, picture.plan.height
