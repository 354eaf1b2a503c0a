"""Cell outlines for a laser-cut diffuser grid, in mm.

Every edge shared by two cells is emitted once (a laser must not cut twice), cell edges on the
panel's border are left out, and the border itself is one closed outline. y is flipped (SVG y runs
down). Vertices are exact, so an edge is the same pair of points in both of its cells.
"""
from __future__ import annotations

from fractions import Fraction

from .geometry import cells
from .model import Layout

STROKE_MM = 0.01  # a hairline: laser software cuts strokes this thin as vector lines


def unique_edges(layout: Layout) -> list[tuple]:
    """Interior cell edges as exact point pairs in lattice units, each once, in first-seen order."""
    width, height = layout.grid[0] * layout.cells, layout.grid[1] * layout.cells

    def on_border(p, q) -> bool:
        return any(p[k] == q[k] == edge for k, edges in ((0, (0, width)), (1, (0, height))) for edge in edges)

    seen: dict[frozenset, tuple] = {}
    for poly in cells(layout):
        for p, q in zip(poly, poly[1:] + poly[:1]):
            if not on_border(p, q):
                seen.setdefault(frozenset((p, q)), (p, q))
    return list(seen.values())


def svg(layout: Layout) -> str:
    w, h = layout.size_mm
    n = layout.cells
    panel_w, panel_h = layout.panel_mm
    fw, fh, top = Fraction(w) / n, Fraction(h) / n, Fraction(panel_h)

    def mm(p) -> tuple[str, str]:
        return f"{float(p[0] * fw):.4f}", f"{float(top - p[1] * fh):.4f}"

    lines = []
    for p, q in unique_edges(layout):
        (x1, y1), (x2, y2) = mm(p), mm(q)
        lines.append(f'  <line x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}"/>')
    title = f"{layout.name} ({layout.layout_id}): {layout.cells_total} cells"
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{panel_w:g}mm" height="{panel_h:g}mm" '
        f'viewBox="0 0 {panel_w:g} {panel_h:g}">\n'
        f"  <title>{title}</title>\n"
        f'  <g id="cells" fill="none" stroke="#000000" stroke-width="{STROKE_MM}" data-layout-id="{layout.layout_id}">\n'
        f'  <rect id="outline" x="0" y="0" width="{panel_w:g}" height="{panel_h:g}"/>\n'
        + "\n".join(lines)
        + "\n  </g>\n</svg>\n"
    )
