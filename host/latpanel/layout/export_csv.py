"""Pick-and-place file: one row per LED, centre in the panel frame (mm, origin bottom-left, y up)."""
from __future__ import annotations

import csv
import io

from .geometry import centres, to_mm
from .model import Layout

HEADER = ["designator", "cell", "module", "x_mm", "y_mm", "rotation", "side"]


def pick_and_place(layout: Layout) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(HEADER)
    for cell, p in enumerate(centres(layout)):
        x, y = to_mm(layout, p)
        writer.writerow([f"LED{cell + 1}", cell, cell // layout.cells, f"{x:.3f}", f"{y:.3f}", 0, "top"])
    return out.getvalue()
