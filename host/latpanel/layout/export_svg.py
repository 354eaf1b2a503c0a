"""A laser-cut diffuser grid for the panel, in mm (SVG user unit = 1 mm, y flipped: SVG y runs down).

Two styles:
- walls (default): the grid is ONE piece. Each cell becomes a closed hole, the cell inset by half the
  wall (by the frame width along the panel's outer edge), so neighbouring holes leave a wall of the
  given thickness and an outer frame holds them. Cut paths are offset by half the kerf, so the laser,
  which removes kerf/2 on each side of its path, leaves exactly those walls: hole paths lie kerf/2
  further in, the outer outline kerf/2 further out. Holes come first, in global cell order, the outer
  outline last (cutting the part free is the last cut).
- outlines: every edge shared by two cells is cut once (a laser must not cut twice), cell edges on the
  panel's border are left out and the border is one closed outline: the cells come out loose.

Vertices come from geometry.cell_vertices, correctly rounded from the exact ones, so an edge shared by
two cells is the same pair of floats in both.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .geometry import cell_vertices
from .inset import clip, inset, width
from .model import Layout

STROKE_MM = 0.01  # a hairline: laser software cuts strokes this thin as vector lines
DEFAULT_WALL_MM = 1.0


@dataclass(frozen=True)
class Walls:
    wall_mm: float = DEFAULT_WALL_MM  # between neighbouring holes
    kerf_mm: float = 0.0  # width the laser cuts away; 0 cuts on the nominal outlines
    frame_mm: float | None = None  # material between the outer edge and the edge cells; None = wall

    @property
    def frame(self) -> float:
        return self.wall_mm if self.frame_mm is None else self.frame_mm


def _cells_mm(layout: Layout):
    """(xy in lattice units, the same in mm, start, nxt, on_border): cell k's vertices are
    xy[start[k]:start[k+1]]; edge i runs from vertex i to vertex nxt[i] of its cell and lies on the
    panel's outer edge when on_border[i]."""
    xy, start = cell_vertices(layout)
    n = layout.cells
    width_u, height_u = layout.grid[0] * n, layout.grid[1] * n
    nxt = np.arange(1, len(xy) + 1)
    nxt[start[1:] - 1] = start[:-1]
    p, q = xy, xy[nxt]
    # lattice-unit coordinates of the panel's sides are small integers, exact in floats
    on_border = (((p[:, 0] == q[:, 0]) & ((p[:, 0] == 0) | (p[:, 0] == width_u)))
                 | ((p[:, 1] == q[:, 1]) & ((p[:, 1] == 0) | (p[:, 1] == height_u))))
    w, h = layout.size_mm
    return xy, xy * (w / n, h / n), start, nxt, on_border


def unique_edges(layout: Layout) -> np.ndarray:
    """Interior cell edges in mm, (E, 2, 2), each once, in first-seen order and orientation."""
    xy, mm, start, nxt, on_border = _cells_mm(layout)
    keep = np.flatnonzero(~on_border)
    p, q = xy[keep], xy[nxt[keep]]
    swap = (p[:, 0] > q[:, 0]) | ((p[:, 0] == q[:, 0]) & (p[:, 1] > q[:, 1]))
    key = np.where(swap[:, None], np.hstack([q, p]), np.hstack([p, q]))
    first, _ = _groups(key)
    chosen = keep[np.sort(first)]
    return np.stack([mm[chosen], mm[nxt[chosen]]], axis=1)


def _groups(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of key that are equal form a group: (first row of each group, group of each row).
    A lexsort of the columns; np.unique(axis=0) does the same through a much slower structured sort."""
    order = np.lexsort(key.T[::-1])
    ordered = key[order]
    new = np.ones(len(key), bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.empty(len(key), np.int64)
    group[order] = np.cumsum(new) - 1
    first = np.minimum.reduceat(order, np.flatnonzero(new))
    return first, group


def holes(layout: Layout, walls: Walls) -> list[np.ndarray]:
    """The cut path of every cell's hole in panel mm (y up), counter-clockwise, by global cell index.

    Cells of one shape (the interior cells are all one translated shape) are inset once.
    UserError naming the wall and the cell when a cell is too small for it.
    """
    _, mm, start, _, on_border = _cells_mm(layout)
    half_kerf = walls.kerf_mm / 2
    distance = np.where(on_border, walls.frame, walls.wall_mm / 2) + half_kerf
    counts = np.diff(start)
    out: list[np.ndarray | None] = [None] * len(counts)
    for k in np.unique(counts).tolist():
        members = np.flatnonzero(counts == k)
        rows = start[members][:, None] + np.arange(k)[None, :]
        verts, dist = mm[rows], distance[rows]
        rel = verts - verts[:, :1]
        key = np.concatenate([np.rint(rel.reshape(len(members), -1) * 1e9), np.rint(dist * 1e9)], axis=1)
        firsts, which = _groups(key.astype(np.int64))
        insets = []
        for j in firsts.tolist():
            shape = inset(rel[j], dist[j])
            if shape is None:
                _too_small(layout, int(members[j]), rel[j], walls)
            insets.append(shape)
        for j, cell in enumerate(members.tolist()):
            out[cell] = insets[which[j]] + verts[j, 0]
    # cells reaching into the frame's band (a hole lies inside its cell)
    lo, hi = np.minimum.reduceat(mm, start[:-1]), np.maximum.reduceat(mm, start[:-1])
    margin = walls.frame + half_kerf
    pw, ph = layout.panel_mm
    near = (lo[:, 0] < margin) | (lo[:, 1] < margin) | (hi[:, 0] > pw - margin) | (hi[:, 1] > ph - margin)
    return _within_frame(layout, out, np.flatnonzero(near).tolist(), margin, walls)


def _within_frame(layout: Layout, holes: list[np.ndarray], cells: list[int], margin: float,
                  walls: Walls) -> list[np.ndarray]:
    """Holes of these cells cut back to the panel less the frame: the frame is a band along the outer
    edge, which can reach into cells that only touch the edge at a corner, or into the second row
    when edge cells are thinner than the frame."""
    pw, ph = layout.panel_mm
    sides = [(-1.0, 0.0, -margin), (1.0, 0.0, pw - margin), (0.0, -1.0, -margin), (0.0, 1.0, ph - margin)]
    for cell in cells:
        cut = clip(holes[cell], sides)
        if cut is None:
            option = f"--frame {walls.frame:g}" if walls.frame_mm is not None else f"--wall {walls.wall_mm:g}"
            raise UserError(f"{option}: cell {cell} of {layout.name} lies within the {walls.frame:g} mm frame "
                            f"along the panel's edge (kerf {walls.kerf_mm:g} mm): no hole is left of it")
        holes[cell] = cut
    return holes


def _too_small(layout: Layout, cell: int, poly: np.ndarray, walls: Walls):
    raise UserError(
        f"--wall {walls.wall_mm:g}: cell {cell} of {layout.name} is only {width(poly):.3g} mm across "
        f"(cells {layout.min_dist_mm:.3g} mm apart), too small for {walls.wall_mm:g} mm walls, a "
        f"{walls.frame:g} mm frame and a {walls.kerf_mm:g} mm kerf")


def _num(v: float) -> str:
    text = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _path(k: int) -> str:
    """The format of a closed path of k vertices (one % per hole: formatting is most of the time)."""
    return '    <path d="M ' + " L ".join(["%.4f %.4f"] * k) + ' Z"/>'


def _header(layout: Layout, x0: float, y0: float, w: float, h: float, what: str) -> str:
    title = f"{layout.name} ({layout.layout_id}): {layout.cells_total} cells, {what}"
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{_num(w)}mm" height="{_num(h)}mm" '
            f'viewBox="{_num(x0)} {_num(y0)} {_num(w)} {_num(h)}">\n'
            f"  <title>{title}</title>\n")


def svg(layout: Layout, style: str = "walls", walls: Walls | None = None) -> str:
    if style == "outlines":
        return _outlines(layout)
    return _walls(layout, walls or Walls())


def _outlines(layout: Layout) -> str:
    panel_w, panel_h = layout.panel_mm
    edges = unique_edges(layout)
    flipped = edges.copy()
    flipped[..., 1] = panel_h - edges[..., 1]
    lines = ('  <line x1="%.4f" y1="%.4f" x2="%.4f" y2="%.4f"/>\n' * len(edges)) % tuple(flipped.ravel().tolist())
    return (_header(layout, 0, 0, panel_w, panel_h, "cell outlines (loose cells)")
            + f'  <g id="cells" fill="none" stroke="#000000" stroke-width="{STROKE_MM}" '
              f'data-layout-id="{layout.layout_id}">\n'
            + f'  <rect id="outline" x="0" y="0" width="{panel_w:g}" height="{panel_h:g}"/>\n'
            + lines + "  </g>\n</svg>\n")


def _walls(layout: Layout, walls: Walls) -> str:
    panel_w, panel_h = layout.panel_mm
    half_kerf = walls.kerf_mm / 2
    cut = holes(layout, walls)
    flat = np.concatenate(cut)
    flat[:, 1] = panel_h - flat[:, 1]
    values = flat.ravel().tolist()
    paths, formats, at = [], {}, 0
    for hole in cut:
        m = len(hole)
        fmt = formats.get(m) or formats.setdefault(m, _path(m))
        paths.append(fmt % tuple(values[at:at + 2 * m]))
        at += 2 * m
    h = half_kerf
    corners = [(-h, -h), (panel_w + h, -h), (panel_w + h, panel_h + h), (-h, panel_h + h)]
    outline = "M " + " L ".join(f"{_num(x)} {_num(y)}" for x, y in corners) + " Z"
    what = (f"one-piece grid: {walls.wall_mm:g} mm walls, {walls.frame:g} mm frame, "
            f"cut paths offset for a {walls.kerf_mm:g} mm kerf")
    return (_header(layout, -h, -h, panel_w + 2 * h, panel_h + 2 * h, what)
            + f'  <g id="diffuser" fill="none" stroke="#000000" stroke-width="{STROKE_MM}" '
              f'data-layout-id="{layout.layout_id}" data-wall-mm="{walls.wall_mm:g}" '
              f'data-frame-mm="{walls.frame:g}" data-kerf-mm="{walls.kerf_mm:g}">\n'
            + '  <g id="holes">\n' + "\n".join(paths) + "\n  </g>\n"
            + f'  <path id="outline" d="{outline}"/>\n'
            + "  </g>\n</svg>\n")
