"""Pick-and-place files for ONE module: the modules are identical boards, so one file places them all.

Coordinates are in the module's own frame (mm, origin at its bottom-left corner, x right, y up: set
the PCB tool's placement origin there), designators D1..Dn by lattice index (D(i+1) is cell i of
every module), each LED unrotated on the top side, value and footprint from the layout's `led`.

- kicad-pos: KiCad's ASCII footprint position file (.pos), as pcbnew's PLACE_FILE_EXPORTER writes
  it: `###`/`##` header comments, a `# Ref Val Package PosX PosY Rot Side` column line, columns
  padded with two spaces, numbers %9.4f / %8.4f, side `top`, `## End`.
- jlcpcb-cpl: JLCPCB's component placement list, CSV with the header they document,
  `Designator,Mid X,Mid Y,Layer,Rotation`, mm, layer `Top`.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass

from ..errors import UserError
from .model import Layout
from .points import exact_points

KICAD_COLUMNS = ("Ref", "Val", "Package", "PosX", "PosY", "Rot", "Side")
JLCPCB_COLUMNS = ("Designator", "Mid X", "Mid Y", "Layer", "Rotation")


def module_positions(layout: Layout) -> list[tuple[float, float]]:
    """(x, y) in mm of cell i of a module, in the module's frame, by lattice index."""
    lat = layout.lattice
    den, pts = exact_points(lat.n, lat.g, layout.document["module"]["lattice"]["shift"])
    w, h = layout.size_mm
    return [(x * w / den, y * h / den) for x, y in pts]


def designator(cell: int) -> str:
    return f"D{cell + 1}"


def _led(layout: Layout, what: str):
    if layout.led is None:
        raise UserError(f"{layout.source}: --format {what} needs the LED part: add "
                        '"led": {"part": ..., "footprint": ..., "package_mm": [w, h]} to the layout')
    return layout.led


def kicad_pos(layout: Layout) -> str:
    led = _led(layout, "kicad-pos")
    refs = [designator(i) for i in range(layout.cells)]
    val, pkg = led.part, led.footprint_name
    # pcbnew's minimum column widths (8, 8, 16), widened to the longest entry
    lr, lv, lp = max(8, max(map(len, refs))), max(8, len(val)), max(16, len(pkg))
    out = [
        f"### Footprint positions - one module of {layout.name} (layout {layout.layout_id}; the panel has "
        f"{layout.module_count} identical module{'s' if layout.module_count > 1 else ''}) ###",
        "### Printed by latpanel layout export",
        "## Unit = mm, Angle = deg.",
        "## Side : top",
        f"{'# Ref':<{lr}}  {'Val':<{lv}}  {'Package':<{lp}}  {'PosX':>9.9}  {'PosY':>9.9}  {'Rot':>8.8}  Side",
    ]
    for ref, (x, y) in zip(refs, module_positions(layout)):
        out.append(f"{ref:<{lr}}  {val:<{lv}}  {pkg:<{lp}}  {x:9.4f}  {y:9.4f}  {0:8.4f}  top")
    out.append("## End")
    return "\n".join(out) + "\n"


def jlcpcb_cpl(layout: Layout) -> str:
    _led(layout, "jlcpcb-cpl")
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(JLCPCB_COLUMNS)
    for i, (x, y) in enumerate(module_positions(layout)):
        writer.writerow([designator(i), f"{x:.4f}", f"{y:.4f}", "Top", 0])
    return text.getvalue()


@dataclass(frozen=True)
class Overhang:
    count: int  # LEDs whose package reaches past the module's edge
    worst_mm: float  # by how much the worst one does
    worst_cell: int
    edge_mm: float  # how far that LED's centre is from the edge it crosses


def overhang(layout: Layout) -> Overhang | None:
    """The LEDs whose package would reach past their module's edge, or None if none does."""
    if layout.led is None:
        return None
    w, h = layout.size_mm
    pw, ph = layout.led.package_mm
    count, worst = 0, None
    for cell, (x, y) in enumerate(module_positions(layout)):
        # distance from the centre to each edge, less the half package facing it
        gaps = [(x, pw), (w - x, pw), (y, ph), (h - y, ph)]
        edge, size = min(gaps, key=lambda g: g[0] - g[1] / 2)
        over = size / 2 - edge
        if over > 1e-9:
            count += 1
            if worst is None or over > worst.worst_mm:
                worst = Overhang(0, over, cell, edge)
    if worst is None:
        return None
    return Overhang(count, worst.worst_mm, worst.worst_cell, worst.edge_mm)


def overhang_warning(layout: Layout) -> str | None:
    """One line for stderr when some LED packages would overhang the module edge."""
    found = overhang(layout)
    if found is None:
        return None
    led = layout.led
    pw, ph = led.package_mm
    return (f"the {pw:g} x {ph:g} mm package of {led.part} overhangs the module edge at {found.count} of "
            f"{layout.cells} LEDs, by up to {found.worst_mm:.3f} mm ({designator(found.worst_cell)} sits "
            f"{found.edge_mm:.3f} mm from the edge)")
