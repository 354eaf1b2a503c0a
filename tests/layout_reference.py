"""LED positions straight from a layout document's definition (paper section 2: x_i = (i g / n +
shift) mod 1, scaled to the module), independent of latpanel.layout: what the exports are checked
against."""
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def document(name):
    return json.loads((ROOT / "hw_layouts" / f"{name}.json").read_text())


def lattice_points(doc):
    """(x, y) in mm of lattice index i in its module."""
    n = doc["module"]["cells"]
    g1, g2 = doc["module"]["lattice"]["g"]
    s1, s2 = doc["module"]["lattice"]["shift"]
    w, h = doc["module"]["size_mm"]
    return [(((i * g1 / n) + s1) % 1.0 * w, ((i * g2 / n) + s2) % 1.0 * h) for i in range(n)]


def leds_mm(doc):
    """Every LED of the panel in panel mm (y up), by global index (module order "rows")."""
    w, h = doc["module"]["size_mm"]
    cols, rows = doc["modules"]["grid"]
    assert doc["modules"]["order"] == "rows"
    order = [(c, r) for r in range(rows) for c in range(cols)]
    return np.array([(c * w + x, r * h + y) for c, r in order for x, y in lattice_points(doc)])
